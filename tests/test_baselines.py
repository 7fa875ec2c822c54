"""Formation-based and payload-leader baselines: open-loop numbers and point-mass closed loops."""
from __future__ import annotations

import copy
import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from flightstack.control import make_controller
from flightstack.control.baselines import BASELINE_ADDITIONS, FormationController, PayloadLeaderController, assign_slots, slot_offsets
from flightstack.plan import build_plan
from flightstack.control.types import Neighbour, Observation, ReferenceSample
from mission.loader import parse_mission
from swarmlift.campaign.grid import load_grid

ROOT = Path(__file__).resolve().parents[1]


def fig5_mission(method="formation", **controller):
    d = copy.deepcopy(load_grid(ROOT / "mission/campaigns/fig5.yaml").base_mission)
    d["controller"].update(type=method, transport_start_s=2.0, **controller)
    d["robots"]["ring_radius_m"] = 1.6          # the geometry the numbers below are worked out for
    for tuned in ("formation_gains", "leader_gains"):   # the baselines' default gains, not the grid's tuned ones
        d["controller"].pop(tuned, None)
    return parse_mission(d)


def make(cls, m, k, **kw):
    return cls(m, k, build_plan(m, k).design, **kw)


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
    c = make(FormationController, m, 1)
    o = slot_offsets(c.design)
    assert np.allclose(np.hypot(o[:, 0], o[:, 1]), 1.6)
    assert np.allclose(np.degrees(np.arctan2(o[:, 1], o[:, 0]))[:3], [0, 36, 72])
    # payload top 0.1 above its centre + vertical cable extent sqrt(2.02^2 - 1.6^2) + hook 0.12
    assert np.allclose(o[:, 2], 0.1 + np.sqrt(2.02 ** 2 - 1.6 ** 2) + 0.12, atol=1e-6)


def test_neighbours_are_matched_to_slots_without_identity():
    offs = slot_offsets(make(FormationController, fig5_mission(), 1).design)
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
    c = make(FormationController, m, 1)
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
    c_short = make(FormationController, fig5_mission(), 1)
    c_short.range_m = 1.2
    assert c_short.compute(obs_at(slots[0], nbs), ref).terms["neighbours_used"] == 2


def test_payload_leader_shifts_its_slot_by_the_payload_error():
    m = fig5_mission("payload_leader")
    c = make(PayloadLeaderController, m, 2)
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
    off = make(PayloadLeaderController, fig5_mission("payload_leader", additions={"effective_mass": False}), 1)
    ref = still_ref(off)
    out = off.compute(obs_at(ref.payload_ref_m + off.offsets[0], payload=ref.payload_ref_m, force=[-4.0, 0.0, -5.0]),
                      ref)
    assert out.terms["tension_ff"] == pytest.approx([4.0 / off.mass_kg, 0.0, 0.0])
    c = make(PayloadLeaderController, m, 1)
    ref = still_ref(c)
    slot = ref.payload_ref_m + c.offsets[0]
    out = c.compute(obs_at(slot, payload=ref.payload_ref_m, force=[-4.0, 0.0, -5.0]), ref)
    # effective_mass (default): the autopilot's hover thrust carries the 5 N vertical share
    assert out.terms["tension_ff"] == pytest.approx([4.0 / (c.mass_kg + 5.0 / 9.81), 0.0, 0.0])
    assert out.terms["m_eff"] == pytest.approx(c.mass_kg + 5.0 / 9.81)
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
    sim = PointMassSwarm(m, seed=1, controllers=[make(cls, m, k) for k in range(1, 11)])
    rec = sim.run(26.0)
    e = np.linalg.norm(rec["payload_m"] - rec["payload_ref_m"], axis=1)[rec["t_s"] > 2.0]
    assert np.median(e) < 0.4 and e.max() < 1.5
    assert np.linalg.norm(rec["payload_m"][-1] - [10.0, 0.0, 3.0]) < 0.5       # delivered to the goto point
    assert rec["tension_n"][-50:].mean() > 3.0                                  # every robot carries a share
    # a strawman check: with the feedback switched off the same baseline must do much worse
    weak = [make(cls, m, k, **({"k_t": 0.05, "c_t": 0.3, "k_c": 0.0} if method == "formation"
                         else {"k_p": 0.05, "k_d": 0.3, "k_e": 0.0})) for k in range(1, 11)]
    rec_w = PointMassSwarm(m, seed=1, controllers=weak).run(26.0)
    e_w = np.linalg.norm(rec_w["payload_m"] - rec_w["payload_ref_m"], axis=1)[rec_w["t_s"] > 2.0]
    assert np.median(e_w) > 2 * np.median(e)


# ---- golden trajectories: scripted steps, outputs recorded before the baselines' rewrite ---------
# (tests/golden/baselines.json; `python tests/test_baselines.py --record-golden` rewrites it)

GOLDEN = ROOT / "tests" / "golden" / "baselines.json"
GOLDEN_RTOL = 1e-9
# the baselines as recorded: none of the dissipative law's engineering but their own feed-forward
OLD_BASELINE = {k: k == "tension_feedforward" for k in BASELINE_ADDITIONS}


def _wiggle(k: int, j: int, amp: float) -> np.ndarray:
    return amp * np.array([math.sin(0.37 * k + 1.3 * j), math.cos(0.23 * k + 0.7 * j), math.sin(0.11 * k + 2.1 * j)])


def golden_scenarios():
    """(name, controller, steps): each baseline on the Fig. 5 mission with neighbours near, off
    and far from their slots, appearing and disappearing, a stray track, the payload and the cable
    force sometimes unknown, and hard reference accelerations (saturation)."""
    out = []
    for method, robot in (("formation", 2), ("payload_leader", 3)):
        m = fig5_mission(method, additions=OLD_BASELINE)   # as recorded
        cls = FormationController if method == "formation" else PayloadLeaderController
        c = cls(m, robot, build_plan(m, robot).design)
        offs = slot_offsets(c.design)
        steps = []
        for k in range(120):
            t = 2.0 + 0.02 * k
            p_ref = np.array([0.4 * 0.02 * k, 0.0, 3.0])
            acc = [9.0 * math.sin(0.4 * k), 0.0, 6.0] if 80 <= k < 95 else [0.1 * math.sin(0.1 * k), 0.0, 0.0]
            ref = ReferenceSample(t, p_ref + [0, 0, c.node_offset_m], np.array([0.4, 0.0, 0.05 * math.cos(0.2 * k)]),
                                  np.asarray(acc, float), p_ref)
            pay = p_ref + _wiggle(k, 9, 0.15)
            amp = 0.1 if k < 40 else 0.6
            nbs = [Neighbour(100 + j + 20 * (k // 50), pay + offs[j] + _wiggle(k, j, amp), _wiggle(k + 4, j, 0.3))
                   for j in range(10) if j != robot - 1 and (k // 7 + j) % 4 != 0]
            if k % 11 == 5:
                nbs.append(Neighbour(999, pay + [9.0, 9.0, 1.0], np.zeros(3)))        # stray track
            x = pay + offs[robot - 1] + _wiggle(k, 0, 0.3) + ([2.0, 0, 0] if 60 <= k < 70 else 0.0)
            o = Observation(t, x, _wiggle(k + 2, 0, 0.4), nbs, None if k % 6 == 1 else pay,
                            None if k % 4 == 0 else _wiggle(k, 5, 0.2),
                            None if k % 9 == 2 else np.array([-3.0, 1.0, -9.0]) + _wiggle(k, 7, 1.0),
                            k < 110)
            steps.append((o, ref))
        out.append((method, c, steps))
    return out


def _golden_row(out) -> dict:
    row = {"acceleration_m_s2": out.acceleration_m_s2}
    row.update(out.terms)
    return {k: np.asarray(v, dtype=float).tolist() for k, v in row.items()}


def record_golden() -> None:
    data = {}
    for name, c, steps in golden_scenarios():
        rows = [_golden_row(c.compute(o, r)) for o, r in steps]
        data[name] = {k: [r[k] for r in rows] for k in rows[0]}
    txt = json.dumps(data, separators=(",", ":"))
    GOLDEN.write_text(re.sub(r"-?\d+\.\d{13,}(e-?\d+)?", lambda mt: repr(float(f"{float(mt.group()):.13g}")), txt)
                      + "\n")



@pytest.mark.parametrize("name", ["formation", "payload_leader"])
def test_baseline_reproduces_the_golden_trajectory(name):
    from tests.test_control import golden_mismatch
    want = json.loads(GOLDEN.read_text())[name]
    [(_, c, steps)] = [s for s in golden_scenarios() if s[0] == name]
    rows = [_golden_row(c.compute(o, r)) for o, r in steps]
    assert golden_mismatch(rows, want, GOLDEN_RTOL) == []


if __name__ == "__main__" and "--record-golden" in sys.argv:
    record_golden()


def test_engineering_resting_slack_and_payload_error_integral():
    """resting_payload: with the reference payload on the ground the slot is flown takeoff_slack_m
    lower and nothing is fed forward; centre_integral: a payload steadily 0.5 m east of its
    reference shifts the slot west by 0.5 m x dt / CENTRE_TAU_S per step."""
    from flightstack.control import kernels as K
    m = fig5_mission("formation", additions={"effective_mass": False})
    c = make(FormationController, m, 1)
    hh = c.design.half_height_m
    rest = ReferenceSample(1.0, np.array([0.0, 0.0, hh + c.node_offset_m]), np.zeros(3), np.zeros(3),
                           np.array([0.0, 0.0, hh]))
    slot = rest.q0_m + c.d[0]
    out = c.compute(obs_at(slot, payload=rest.payload_ref_m, force=[-4.0, 0.0, -5.0]), rest)
    assert out.terms["beta"] == 0.0 and np.all(out.terms["tension_ff"] == 0.0)
    assert out.terms["slot_m"][2] == pytest.approx(slot[2] - m.controller.takeoff_slack_m)
    assert out.acceleration_m_s2[2] == pytest.approx(-c.gains.k_t * m.controller.takeoff_slack_m)
    c2 = make(FormationController, m, 1)
    ref = still_ref(c2)
    slot = ref.q0_m + c2.d[0]
    for k in range(11):                          # 10 steps of 0.02 s after the first
        out = c2.compute(obs_at(slot, payload=ref.payload_ref_m + [0.5, 0, 0], t=1.0 + 0.02 * k), ref)
    shift = 10 * 0.5 * 0.02 / K.CENTRE_TAU_S
    assert out.terms["centre_shift_m"][0] == pytest.approx(shift)
    assert out.acceleration_m_s2[0] == pytest.approx(-c2.gains.k_t * shift)
    off = make(FormationController, fig5_mission("formation", additions={"effective_mass": False,
                                                                         "centre_integral": False}), 1)
    for k in range(11):
        out = off.compute(obs_at(slot, payload=ref.payload_ref_m + [0.5, 0, 0], t=1.0 + 0.02 * k), ref)
    assert out.acceleration_m_s2[0] == pytest.approx(0.0, abs=1e-12)
