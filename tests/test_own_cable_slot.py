"""controller.takeoff.own_cable_slot: the own taut cable measured at the hand-over (own hook to the
perceived payload's hook), handed to every outer loop as its slot's vertical shift (and refused
without a pretension)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from flightstack.control.baselines import FormationController, PayloadLeaderController
from flightstack.control.dissipative import DissipativeController
from flightstack.plan import build_plan
from mission.schema import TakeoffControl
from tests.test_baselines import fig5_mission, make, obs_at, still_ref


def test_schema_refuses_own_cable_slot_without_a_pretension():
    with pytest.raises(ValidationError, match="own_cable_slot needs pretension_fraction"):
        TakeoffControl(hold_position=True, own_cable_slot=True)
    assert TakeoffControl(hold_position=True, pretension_fraction=0.3, own_cable_slot=True).own_cable_slot
    assert TakeoffControl().own_cable_slot is False


@pytest.mark.parametrize("cls, gain", [(FormationController, "k_t"), (PayloadLeaderController, "k_p")])
def test_baseline_slot_shifted_by_the_cable_lift(cls, gain):
    m = fig5_mission("formation" if cls is FormationController else "payload_leader")
    ctrl = make(cls, m, 1)
    ref = still_ref(ctrl)
    x = ref.payload_ref_m + ctrl.offsets[0]
    a0 = ctrl.compute(obs_at(x, payload=ref.payload_ref_m), ref).acceleration_m_s2
    ctrl.set_cable_lift(-0.8)
    ctrl.reset()                                   # the lift survives a reset (a re-entered OFFBOARD)
    a1 = ctrl.compute(obs_at(x, payload=ref.payload_ref_m, t=1.02), ref).acceleration_m_s2
    assert a1[2] - a0[2] == pytest.approx(-0.8 * getattr(ctrl.gains, gain), rel=1e-9)
    np.testing.assert_allclose(a1[:2], a0[:2], atol=1e-12)


def test_dissipative_rest_length_shortened_by_the_lift():
    m = fig5_mission("dissipative")
    d = build_plan(m, 2).design
    ctrl = DissipativeController(m, 2, d)
    l0, ratio = float(ctrl.params["l_i0_m"]), float(ctrl.params["yield_ratio"])
    assert l0 == float(d.l_i0_m[1]) and ratio > 1.0
    ctrl.set_cable_lift(0.5)
    ctrl.reset()
    assert float(ctrl.params["l_i0_m"]) == pytest.approx(l0 - 0.5 * ratio)
    ctrl.set_cable_lift(0.0)
    assert float(ctrl.params["l_i0_m"]) == l0


def test_agent_measures_its_cable_the_first_time_it_is_taut_and_hands_the_lift_over_ramped_and_clipped():
    from tests.test_agent import make_agent
    tk = {"hold_position": True, "pretension_fraction": 0.3, "own_cable_slot": True}
    m, link, a = make_agent(controller={"type": "formation", "takeoff": tk})
    d, i = a.plan.design, a.plan.index
    r, v, az = float(d.radius_m[i]), float(d.vertical_m[i]), float(d.azimuth_rad[i])
    pay = np.array([0.3, -0.2, 0.125])

    class Take:                                   # the take-off's pretension threshold
        pretension_n = 3.0
    a._slot = Take()

    def at(length, tension_n, seen=True):
        hook = pay + [r * math.cos(az), r * math.sin(az), d.half_height_m + math.sqrt(max(length ** 2 - r * r, 0))]
        u = (pay + [0, 0, d.half_height_m] - hook) / np.linalg.norm(pay + [0, 0, d.half_height_m] - hook)
        a._obs = obs_at(hook + [0, 0, d.hook_below_m], payload=pay if seen else None, force=tension_n * u)
        a._cable_lift_pending, a._cable_lift_target_m, a._cable_lift_m = True, 0.0, 0.0
        a.ctrl.set_cable_lift(0.0)
        for k in range(500):                      # 10 s of transport ticks at 50 Hz
            a._own_cable_lift(0.02 * k)
            if k == 0:
                first = a.ctrl.cable_lift_m
        assert abs(first) <= 0.3 / 50 + 1e-12     # handed over at 0.3 m/s, not in one step
        return a.ctrl.cable_lift_m

    L = a.plan.cable_length_m
    assert at(0.8 * L, 5.0) == pytest.approx(math.sqrt((0.8 * L) ** 2 - r * r) - v, abs=1e-9)
    assert at(1.2 * L, 5.0) == pytest.approx(math.sqrt((1.2 * L) ** 2 - r * r) - v, abs=1e-9)
    assert at(3.0 * L, 5.0) == 1.5 and at(0.5 * r, 5.0) == -1.5          # clipped either way
    assert at(0.8 * L, 2.0) == 0.0 and a._cable_lift_pending      # slack (below the pretension): not yet
    assert at(0.8 * L, 5.0, seen=False) == 0.0     # payload not perceived: not yet, nominal slot
    a._cable_lift_pending = True                   # measured later, once taut: the first taut tick counts
    a._obs = obs_at(a._obs.position_m, payload=pay, force=[0.0, 0.0, -5.0])
    a._own_cable_lift(0.0)
    assert not a._cable_lift_pending
    assert any("own cable: " in text and "measured" in text for _, text in a.status.events)
