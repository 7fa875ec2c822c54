"""Formation-based and payload-leader baselines: open-loop numbers and point-mass closed loops."""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from flightstack.control import make_controller
from flightstack.plan import build_plan
from flightstack.control.baselines import (FormationController, PayloadLeaderController, assign_slots,
                                           slot_offsets)
from flightstack.control.types import Neighbour, Observation, ReferenceSample
from mission.loader import parse_mission
from swarmlift.campaign.grid import load_grid

ROOT = Path(__file__).resolve().parents[1]


def fig5_mission(method="formation", **controller):
    d = copy.deepcopy(load_grid(ROOT / "mission/campaigns/fig5.yaml").base_mission)
    d["controller"].update(type=method, transport_start_s=2.0, **controller)
    return parse_mission(d)


def still_ref(ctrl, p_ref=(0.0, 0.0, 3.0)):
    p_ref = np.asarray(p_ref, dtype=float)
    q0 = p_ref + [0.0, 0.0, ctrl.node_offset_m]
    return ReferenceSample(t_s=1.0, q0_m=q0, q0_vel_m_s=np.zeros(3), q0_acc_m_s2=np.zeros(3), payload_ref_m=p_ref)


def obs_at(x, neighbours=(), payload=None, force=None, t=1.0):
    nbs = [Neighbour(100 + j, np.asarray(p, float), np.zeros(3)) for j, p in enumerate(neighbours)]
    return Observation(t_s=t, position_m=np.asarray(x, float), velocity_m_s=np.zeros(3), neighbours=nbs,
                       payload_position_m=None if payload is None else np.asarray(payload, float),
                       payload_velocity_m_s=None if payload is None else np.zeros(3),
                       cable_force_n=None if force is None else np.asarray(force, float))


def test_make_controller_builds_the_baselines_by_name():
    assert isinstance(make_controller(build_plan(fig5_mission("formation"), 3)), FormationController)
    assert isinstance(make_controller(build_plan(fig5_mission("payload_leader"), 3)), PayloadLeaderController)


def test_slots_follow_the_mission_layout_and_cable_geometry():
    m = fig5_mission()
    c = FormationController(m, 1)
    o = slot_offsets(c.design)
    assert np.allclose(np.hypot(o[:, 0], o[:, 1]), 1.6)
    assert np.allclose(np.degrees(np.arctan2(o[:, 1], o[:, 0]))[:3], [0, 36, 72])
    # payload top 0.1 above its centre + vertical cable extent sqrt(2.02^2 - 1.6^2) + hook 0.12
    assert np.allclose(o[:, 2], 0.1 + np.sqrt(2.02 ** 2 - 1.6 ** 2) + 0.12, atol=1e-6)


def test_neighbours_are_matched_to_slots_without_identity():
    offs = slot_offsets(FormationController(fig5_mission(), 1).design)
    rng = np.random.default_rng(3)
    i = 4
    order = rng.permutation([j for j in range(10) if j != i])[:6]
    rel = offs[order] - offs[i] + rng.normal(0, 0.1, (6, 3))
    slots, dist = assign_slots(i, offs, rel, gate_m=1.0)
    assert np.array_equal(slots, order) and dist.max() < 0.4
    far = np.vstack([rel, [[8.0, 8.0, 0.0]]])                    # a stray track far from every slot
    slots, _ = assign_slots(i, offs, far, gate_m=1.0)
    assert slots[-1] == -1 and np.array_equal(slots[:-1], order)


def test_formation_feedback_signs_and_magnitudes():
    m = fig5_mission()
    c = FormationController(m, 1)
    ref = still_ref(c)
    slots = ref.q0_m + c.d
    nbs = slots[1:]
    a0 = c.compute(obs_at(slots[0], nbs), ref)
    assert np.allclose(a0.acceleration_m_s2, 0.0, atol=1e-9) and a0.terms["neighbours_used"] == 9
    # robot 0.5 m east of its slot, neighbours in place: tracking + 9 consensus terms pull it back
    a = c.compute(obs_at(slots[0] + [0.5, 0, 0], nbs), ref).acceleration_m_s2
    g = c.gains
    assert a[0] == pytest.approx(-0.5 * (g.k_t + 9 * g.k_c), rel=1e-6) and abs(a[1]) < 1e-9
    # the neighbours all 1 m north of their slots: consensus pulls north, tracking does not
    out = c.compute(obs_at(slots[0], nbs + [0, 1.0, 0]), ref)
    assert out.terms["consensus"][1] == pytest.approx(9 * g.k_c) and np.allclose(out.terms["tracking"], 0)
    # limited perception: only neighbours within range count
    c_short = FormationController(fig5_mission(), 1)
    c_short.range_m = 1.2
    assert c_short.compute(obs_at(slots[0], nbs), ref).terms["neighbours_used"] == 2


def test_payload_leader_shifts_its_slot_by_the_payload_error():
    m = fig5_mission("payload_leader")
    c = PayloadLeaderController(m, 2)
    ref = still_ref(c, (5.0, 0.0, 3.0))
    slot = ref.payload_ref_m + c.offsets[1]
    a = c.compute(obs_at(slot, payload=ref.payload_ref_m), ref).acceleration_m_s2
    assert np.allclose(a, 0.0, atol=1e-9)
    lag = ref.payload_ref_m - [1.0, 0.0, 0.0]                     # payload 1 m behind the reference
    a = c.compute(obs_at(slot, payload=lag), ref).acceleration_m_s2
    g = c.gains
    assert a[0] == pytest.approx(g.k_p * g.k_e, rel=1e-6) and abs(a[1]) < 1e-9
    # payload not perceived: fly the reference slot (no correction, no crash)
    a = c.compute(obs_at(slot + [0, 0.2, 0]), ref).acceleration_m_s2
    assert a[1] == pytest.approx(-0.2 * g.k_p)


def test_cable_force_feed_forward_is_horizontal_and_setpoints_are_saturated():
    m = fig5_mission("payload_leader")
    c = PayloadLeaderController(m, 1)
    ref = still_ref(c)
    slot = ref.payload_ref_m + c.offsets[0]
    out = c.compute(obs_at(slot, payload=ref.payload_ref_m, force=[-4.0, 0.0, -5.0]), ref)
    assert out.terms["tension_ff"] == pytest.approx([4.0 / c.mass_kg, 0.0, 0.0])
    out = c.compute(obs_at(slot + [30.0, 0, 0], payload=ref.payload_ref_m), ref)
    a = out.acceleration_m_s2
    assert out.terms["saturated"] and np.hypot(a[0], a[1]) <= (9.81 + a[2]) * np.tan(np.radians(35)) + 1e-6


@pytest.mark.parametrize("method", ["formation", "payload_leader"])
def test_point_mass_closed_loop_carries_the_nominal_payload(method):
    import sys
    sys.path.insert(0, str(ROOT / "tests"))
    from pointmass import PointMassSwarm
    m = fig5_mission(method)
    cls = FormationController if method == "formation" else PayloadLeaderController
    sim = PointMassSwarm(m, seed=1, controllers=[cls(m, k) for k in range(1, 11)])
    rec = sim.run(26.0)
    e = np.linalg.norm(rec["payload_m"] - rec["payload_ref_m"], axis=1)[rec["t_s"] > 2.0]
    assert np.median(e) < 0.4 and e.max() < 1.5
    assert np.linalg.norm(rec["payload_m"][-1] - [10.0, 0.0, 3.0]) < 0.5       # delivered to the goto point
    assert rec["tension_n"][-50:].mean() > 3.0                                  # every robot carries a share
    # a strawman check: with the feedback switched off the same baseline must do much worse
    weak = [cls(m, k, **({"k_t": 0.05, "c_t": 0.3, "k_c": 0.0} if method == "formation"
                         else {"k_p": 0.05, "k_d": 0.3, "k_e": 0.0})) for k in range(1, 11)]
    rec_w = PointMassSwarm(m, seed=1, controllers=weak).run(26.0)
    e_w = np.linalg.norm(rec_w["payload_m"] - rec_w["payload_ref_m"], axis=1)[rec_w["t_s"] > 2.0]
    assert np.median(e_w) > 2 * np.median(e)
