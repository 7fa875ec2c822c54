"""controller.takeoff.own_cable_slot: the pretension's taut altitude measured against the nominal
cable's, handed to every outer loop as its slot's vertical shift (and refused without a pretension)."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from pydantic import ValidationError

from flightstack.control.baselines import FormationController, PayloadLeaderController
from flightstack.control.dissipative import DissipativeController
from flightstack.manoeuvres import SlotTakeoff
from flightstack.plan import build_plan
from mission.schema import TakeoffControl
from tests.test_baselines import fig5_mission, make, obs_at, still_ref


def test_schema_refuses_own_cable_slot_without_a_pretension():
    with pytest.raises(ValidationError, match="own_cable_slot needs pretension_fraction"):
        TakeoffControl(hold_position=True, own_cable_slot=True)
    assert TakeoffControl(hold_position=True, pretension_fraction=0.3, own_cable_slot=True).own_cable_slot
    assert TakeoffControl().own_cable_slot is False


def test_rest_hold_altitude_is_where_the_cable_went_taut_at_rest():
    cfg = TakeoffControl(hold_position=True, pretension_fraction=0.3, pretension_speed_m_s=0.1, handover_rise_m=0.3)
    tk = SlotTakeoff(cfg, [0.0, 0.0, 0.05], 1.3, 2.5, 3.0, 9.0, 0.02)
    z, t = 1.3, 5.0
    assert tk.rest_hold_altitude_m is None
    while tk.stage in ("climb", "pretension") and t < 9.0:      # taut (5 N) from 1.5 m up
        sp = tk.setpoint(t, [0.0, 0.0, z], 0.0 if z < 1.5 else 5.0, 0.1, engaged=True)
        z, t = sp.position_m[2], t + 0.02
    assert tk.stage == "hold" and tk.rest_hold_altitude_m == tk.z_sp_m and 1.5 <= tk.z_sp_m < 1.52
    late = SlotTakeoff(cfg, [0.0, 0.0, 0.05], 1.3, 2.5, 3.0, 9.0, 0.02)
    z = 1.3
    for k in range(400):                  # still searching when the lift starts: felt at 1.8 m during it
        t = 5.0 + 0.02 * k
        ref_z = 0.1 + max(0.0, t - 9.0) * 0.25
        sp = late.setpoint(t, [0.0, 0.0, z], 5.0 if z >= 1.8 else 0.0, ref_z, engaged=True)
        z = sp.position_m[2]
        if late.felt:
            break
    assert late.felt and late.stage == "lift" and t > 9.0
    assert late.rest_hold_altitude_m is None      # not measured at rest: the nominal slot is kept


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


def test_agent_hands_the_measured_lift_to_its_outer_loop_clipped():
    from tests.test_agent import make_agent
    tk = {"hold_position": True, "pretension_fraction": 0.3, "own_cable_slot": True}
    m, link, a = make_agent(controller={"type": "formation", "takeoff": tk})
    nominal = a._taut_alt_m(1.0)
    short = a._taut_alt_m(0.7)                    # a cable 0.7 x the plan's goes taut this much lower
    assert short < nominal

    class Held:                                   # a take-off whose pretension held the cable at `alt`
        def __init__(self, alt):
            self.rest_hold_altitude_m = alt
    for alt, want in ((short, short - nominal), (nominal - 5.0, -1.5), (nominal + 5.0, 1.5), (None, 0.0)):
        a.ctrl.set_cable_lift(0.0)
        a._slot = Held(alt)
        a._own_cable_lift()
        assert a.ctrl.cable_lift_m == pytest.approx(want, abs=1e-12)
    assert any("own cable: slot" in text for _, text in a.status.events)
