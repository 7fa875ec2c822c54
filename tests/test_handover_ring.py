"""The law's warm start at SlotTakeoff's hand-over and the ring-radius hold (kernels.dissipative_step;
docs/CONTROL.md "Take-off and lift-off", "Faults"): numbers on one robot of the faults ring."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control import kernels as K
from flightstack.control.dissipative import DissipativeController
from flightstack.control.types import Observation, ReferenceSample
from flightstack.manoeuvres import SlotTakeoff
from flightstack.plan import build_plan
from mission.schema import TakeoffControl
from tests.pointmass import make_mission

FAULTS_GAINS = {"tau_hor_s": 2.0, "k_sep": 30.0, "c_sep": 20.0, "sep_fraction": 0.95, "follow_speed_m_s": 0.5}


def _robot1(gains: dict) -> DissipativeController:
    """Robot 1 of the faults campaign's ring (5 robots on 1.2 m, 2.02 m cables, 5 kg)."""
    m = make_mission(n=5, mass_kg=5.0, cable_m=2.02, ring_m=1.2, controller={"gains": gains})
    return DissipativeController(m, 1, build_plan(m, 1).design)


def _hanging(c: DissipativeController, radius_m: float, rise_m: float, tension_n: float = 12.0):
    """Robot 1 on its design bearing, its hook radius_m out and rise_m higher than the design
    drop above the payload hook (1 m up, hanging: beta 1), the cable taut with tension_n."""
    d, hh = c.design, c.design.half_height_m
    az = float(d.azimuth_rad[0])
    pay_hook = np.array([0.0, 0.0, 1.0])
    hook = pay_hook + np.array([radius_m * math.cos(az), radius_m * math.sin(az), float(d.vertical_m[0]) + rise_m])
    force = tension_n * (pay_hook - hook) / np.linalg.norm(pay_hook - hook)
    ref = ReferenceSample(t_s=12.0, q0_m=np.array([0.0, 0.0, 1.0 + c.design.node_offset_m]), q0_vel_m_s=np.zeros(3),
                          q0_acc_m_s2=np.zeros(3), payload_ref_m=pay_hook - [0.0, 0.0, hh])
    obs = Observation(t_s=12.0, position_m=hook + [0.0, 0.0, d.hook_below_m], velocity_m_s=np.zeros(3),
                      payload_position_m=pay_hook - [0.0, 0.0, hh], payload_velocity_m_s=np.zeros(3),
                      cable_force_n=force, attached=True)
    return obs, ref


def test_warm_start_takes_over_a_longer_cable_without_a_vertical_jump():
    c = _robot1(FAULTS_GAINS)
    obs, ref = _hanging(c, float(c.design.radius_m[0]), rise_m=0.5)   # a cable 0.5 m longer vertically
    c.reset()
    cold = c.compute(obs, ref).terms
    assert cold["beta"] == 1.0 and cold["spring_robot"][2] < -5.0          # cold: pulled down to the design drop
    wind = np.array([0.8, -0.3])
    c.warm_start(obs, ref, wind)
    warm = c.compute(obs, ref).terms
    np.testing.assert_allclose(warm["spring_robot"], 0.0, atol=1e-9)      # warm: the spring starts at rest
    assert warm["l_i0"] == pytest.approx(warm["l_i"], abs=1e-9) and warm["l_i"] < cold["l_i0"] - 0.3
    np.testing.assert_allclose(warm["hold"][:2], wind * warm["m_eff"], rtol=1e-12)   # the take-off's wind
    assert warm["hold"][2] == 0.0


def test_the_kernel_reports_the_admittance_yield_the_warm_start_starts_from():
    """yield_p_m (the tension admittance's proportional yield, the kernel's one computation of it):
    (|f| - min(T_nominal, f_max)) / k_yield on a first step (the filter starts at the force), 0 with
    the admittance off; the warm start sets the integral to the rest-length yield minus it."""
    c = _robot1(FAULTS_GAINS)
    obs, ref = _hanging(c, float(c.design.radius_m[0]), rise_m=0.5, tension_n=20.0)
    c.reset()
    t = c.compute(obs, ref).terms
    k_yield, t_nom = float(c.gains["k_yield"]), t["tension_nominal_n"]
    assert t_nom == pytest.approx(12.195, abs=1e-3) and c.f_max_n > t_nom     # 5 kg on 5 cables
    assert t["yield_p_m"] == pytest.approx((20.0 - t_nom) / k_yield, rel=1e-12)     # 0.52 m
    c.warm_start(obs, ref, np.zeros(2))
    want = (c.compute(obs, ref).terms["l_i"] - float(c.params["l_i0_m"])) / float(c.params["yield_ratio"])
    c.warm_start(obs, ref, np.zeros(2))
    assert c.state["yield_i_m"][0] == pytest.approx(want - t["yield_p_m"], rel=1e-12)
    c.additions["tension_admittance"] = False
    c.reset()
    assert c.compute(obs, ref).terms["yield_p_m"] == 0.0


def test_warm_start_caps_and_leaves_a_slack_or_unknown_cable_cold():
    c = _robot1(FAULTS_GAINS)
    obs, ref = _hanging(c, float(c.design.radius_m[0]), rise_m=0.0)
    c.warm_start(obs, ref, np.array([30.0, 0.0]))                          # wind beyond the integral's cap
    t = c.compute(obs, ref).terms
    assert t["hold"][0] == pytest.approx(0.5 * c.f_max_n)                 # kernels.HOR_HOLD_SHARE x f_max
    obs.cable_force_n = None
    c.warm_start(obs, ref, np.array([1.0, 0.0]))
    assert c.state["yield_i_m"][0] == 0.0 and np.all(c.state["hold_hor_n"][0] == 0.0)


def test_ring_radius_pulls_radially_to_the_design_hook_radius_by_hand():
    c = _robot1({**FAULTS_GAINS, "k_radius": 40.0})
    r_d = float(c.design.radius_m[0])
    az = float(c.design.azimuth_rad[0])
    obs, ref = _hanging(c, r_d - 0.3, rise_m=0.0)                          # 0.3 m too far in
    r = c.compute(obs, ref).terms["ring_radius"]
    np.testing.assert_allclose(r, 40.0 * 0.3 * np.array([math.cos(az), math.sin(az), 0.0]), atol=1e-9)   # 12 N out
    obs, ref = _hanging(c, r_d + 0.2, rise_m=0.0)
    assert c.compute(obs, ref).terms["ring_radius"] @ [math.cos(az), math.sin(az), 0.0] == pytest.approx(-8.0)
    obs.payload_position_m = None                                           # payload not perceived: off
    np.testing.assert_array_equal(c.compute(obs, ref).terms["ring_radius"], 0.0)
    off = _robot1(FAULTS_GAINS)                                             # default k_radius 0: off
    obs, ref = _hanging(off, r_d - 0.3, rise_m=0.0)
    np.testing.assert_array_equal(off.compute(obs, ref).terms["ring_radius"], 0.0)


def _pretension_takeoff() -> SlotTakeoff:
    cfg = TakeoffControl(hold_position=True, pretension_fraction=0.3, pretension_speed_m_s=0.1, handover_rise_m=0.3)
    return SlotTakeoff(cfg, [0.0, 0.0, 0.05], 1.3, 2.5, 3.0, 9.0, 0.02)


def test_slot_takeoff_does_not_step_while_not_engaged():
    tk = _pretension_takeoff()
    tk.stage, tk.z_sp_m, tk.felt = "hold", 1.5, True
    tk.setpoint(8.0, [0.3, 0.0, 1.5], 5.0, 0.1, engaged=True)              # airborne, 0.3 m off: integral runs
    int_xy = tk.wind_ff_m_s2.copy()
    for k in range(100):                                                     # 2 s out of OFFBOARD past the lift time
        sp = tk.setpoint(9.0 + 0.02 * k, [0.3, 0.0, 1.5], 0.0, 0.1 + 0.01 * k, engaged=False)
    assert tk.stage == "hold" and tk.z_sp_m == 1.5                         # no lift, no creep on the slack cable
    np.testing.assert_array_equal(tk.wind_ff_m_s2, int_xy)
    np.testing.assert_array_equal(sp.position_m, [0.0, 0.0, 1.5])
    np.testing.assert_array_equal(sp.acceleration_m_s2[:2], [0.0, 0.0])


def test_slot_takeoff_lift_rise_counts_from_where_the_hold_was_found():
    tk = _pretension_takeoff()                                               # held at rest: rise from the rest altitude
    tk.stage, tk.z_sp_m = "pretension", 1.5
    for k in range(3):                                                       # the 40 ms load-cell filter
        tk.setpoint(8.0 + 0.02 * k, [0.0, 0.0, 1.5], 5.0, 0.1, engaged=True)
    assert tk.stage == "hold"
    tk.setpoint(9.3, [0.0, 0.0, 1.5], 5.0, 0.2, engaged=True)              # first tick after the lift time, ref up 0.1
    sp = tk.setpoint(9.4, [0.0, 0.0, 1.5], 5.0, 0.25, engaged=True)
    assert tk.stage == "lift" and sp.position_m[2] == pytest.approx(1.5 + 0.15)
    cfg = TakeoffControl(hold_position=True, pretension_fraction=0.3, pretension_speed_m_s=0.1, handover_rise_m=0.3)
    late = SlotTakeoff(cfg, [0.0, 0.0, 0.05], 2.0, 2.5, 3.0, 9.0, 0.02)    # still climbing when the lift began
    late.setpoint(8.0, [0.0, 0.0, 0.05], 0.0, 0.1, engaged=True)
    late.z_sp_m = 1.2
    for k in range(2):                                                       # cable felt at 1.2 m, ref up 0.2
        late.setpoint(9.5, [0.0, 0.0, 1.2], 5.0, 0.3, engaged=True)
    sp = late.setpoint(9.6, [0.0, 0.0, 1.2], 5.0, 0.35, engaged=True)
    assert late.stage == "lift" and sp.position_m[2] == pytest.approx(1.2 + 0.05)   # its hold belongs to ref 0.3


def test_slot_takeoff_hands_over_once_its_own_cable_carries_the_share():
    cfg = TakeoffControl(hold_position=True, pretension_fraction=0.3, pretension_speed_m_s=0.1, handover_rise_m=0.3,
                         handover_tension_fraction=0.8)
    tk = SlotTakeoff(cfg, [0.0, 0.0, 0.05], 1.3, 2.5, 3.0, 9.0, 0.02, planned_n=10.0)
    tk.stage, tk.z_sp_m, tk.felt = "hold", 1.5, True
    tk.setpoint(9.0, [0.0, 0.0, 1.5], 5.0, 0.1, engaged=True)
    for k in range(50):                                                      # risen 0.4 m, cable at 5 N < 8 N
        tk.setpoint(9.1 + 0.02 * k, [0.0, 0.0, 1.8], 5.0, 0.5, engaged=True)
    assert tk.stage == "lift"
    n = 0
    while not tk.done and n < 200:                                           # 9 N: done once the 0.4 s filter passes 8 N
        tk.setpoint(10.2 + 0.02 * n, [0.0, 0.0, 1.9], 9.0, 0.5, engaged=True)
        n += 1
    assert tk.done and 20 < n < 60                                           # ~0.4 s x ln(4/1) ~ 0.55 s = 28 ticks
    slack = SlotTakeoff(cfg, [0.0, 0.0, 0.05], 1.3, 2.5, 3.0, 9.0, 0.02, planned_n=10.0)
    slack.stage, slack.z_sp_m, slack.felt = "hold", 1.5, True
    slack.setpoint(9.0, [0.0, 0.0, 1.5], 5.0, 0.1, engaged=True)
    slack.setpoint(9.5, [0.0, 0.0, 1.5], 5.0, 1.9, engaged=True)           # 1.8 m up, still light: not yet
    assert slack.stage == "lift"
    slack.setpoint(9.6, [0.0, 0.0, 1.5], 5.0, 2.1, engaged=True)           # 2 m up (HANDOVER_MAX_RISE_M): hand over
    assert slack.done


def test_warm_start_hands_the_vertical_pull_to_the_hold_with_warm_hold_share():
    m = make_mission(n=5, mass_kg=5.0, cable_m=2.02, ring_m=1.2,
                     controller={"gains": FAULTS_GAINS, "takeoff": {"hold_position": True, "warm_handover": True,
                                                                   "warm_hold_share": 1.0}})
    c = DissipativeController(m, 1, build_plan(m, 1).design)
    obs, ref = _hanging(c, float(c.design.radius_m[0]), rise_m=0.0, tension_n=10.0)
    c.warm_start(obs, ref, np.zeros(2))
    t = c.compute(obs, ref).terms
    pull = -float(obs.cable_force_n[2])
    assert t["hold"][2] == pytest.approx(min(pull * t["m_eff"] / c.mass_kg, c.f_max_n))
    assert t["a_unsaturated"][2] == pytest.approx(pull / c.mass_kg, rel=1e-6) or t["hold"][2] == c.f_max_n   # the pull per own mass


def _lead_robot1(lead_m):
    m = make_mission(n=5, mass_kg=5.0, cable_m=2.02, ring_m=1.2,
                     controller={"gains": FAULTS_GAINS, "takeoff": {"liftoff_lead_m": lead_m}})
    return DissipativeController(m, 1, build_plan(m, 1).design)


def _shifted(ref: ReferenceSample, dz_m: float, vz_m_s: float) -> ReferenceSample:
    return ReferenceSample(t_s=ref.t_s, q0_m=ref.q0_m + [0.0, 0.0, dz_m], q0_vel_m_s=np.array([0.3, 0.0, vz_m_s]),
                           q0_acc_m_s2=np.array([0.1, 0.0, 0.0]), payload_ref_m=ref.payload_ref_m + [0.0, 0.0, dz_m])


def test_liftoff_lead_holds_the_law_s_vertical_reference_near_the_perceived_payload_until_it_lifts():
    plain, lead = _robot1(FAULTS_GAINS), _lead_robot1(0.1)
    obs, ref0 = _hanging(plain, float(plain.design.radius_m[0]), rise_m=0.0)
    obs.payload_velocity_m_s = np.array([0.0, 0.0, 0.2])
    for c in (plain, lead):
        c.reset()
    first = _shifted(ref0, 0.5, 1.0)                            # take-over: the payload lags 0.5 m
    np.testing.assert_array_equal(lead.compute(obs, first).terms["acceleration_m_s2"],
                                  plain.compute(obs, first).terms["acceleration_m_s2"])   # no step
    obs.t_s = 12.02
    ahead = ReferenceSample(t_s=12.02, q0_m=ref0.q0_m + [0.0, 0.0, 0.8], q0_vel_m_s=np.array([0.3, 0.0, 1.0]),
                            q0_acc_m_s2=np.array([0.1, 0.0, 0.5]), payload_ref_m=ref0.payload_ref_m + [0.0, 0.0, 0.8])
    held = lead.compute(obs, ahead).terms                       # the reference runs on, the payload not:
    same = _shifted(ref0, 0.5, 0.2)                              # held 0.5 m above it, climbing at its 0.2 m/s
    same.t_s = 12.02
    np.testing.assert_array_equal(held["acceleration_m_s2"], plain.compute(obs, same).terms["acceleration_m_s2"])
    fresh = _robot1(FAULTS_GAINS)
    free = fresh.compute(obs, ahead).terms
    assert free["virtual_node_m"][2] - held["virtual_node_m"][2] == pytest.approx(0.3, abs=1e-9)
    # the payload comes within 0.1 m of its reference: the planned reference from then on
    obs.t_s = ahead.t_s = 12.04
    obs.payload_position_m = obs.payload_position_m + [0.0, 0.0, 0.75]
    lead.compute(obs, ahead)
    assert lead._lifted
    lead.reset()
    assert not lead._lifted and lead._lead_now_m is None       # re-armed at the next take-over


def test_liftoff_lead_is_validated():
    with pytest.raises(ValueError, match="liftoff_lead_m"):
        TakeoffControl(liftoff_lead_m=-0.1)
    assert TakeoffControl().liftoff_lead_m is None


def test_climb_fade_stops_the_admittance_climbing_after_a_payload_above_its_reference():
    plain, fade = _robot1(FAULTS_GAINS), _robot1({**FAULTS_GAINS, "climb_fade_m": 0.2})
    obs, ref = _hanging(plain, float(plain.design.radius_m[0]), rise_m=0.0, tension_n=0.0)   # slack cable
    obs.payload_position_m = obs.payload_position_m + [0.0, 0.0, 0.3]                         # 0.3 m above its reference
    a, b = plain.compute(obs, ref).terms, fade.compute(obs, ref).terms
    assert a["yield_m"] < -0.5 and b["yield_m"] == 0.0
    obs.payload_position_m = obs.payload_position_m - [0.0, 0.0, 0.2]                         # 0.1 m above: half the climb
    plain.reset(); fade.reset()
    a, b = plain.compute(obs, ref).terms, fade.compute(obs, ref).terms
    assert b["yield_m"] == pytest.approx(max(a["yield_m"], -0.5 * K.MAX_YIELD_M))


def test_warm_rest_length_starts_a_robot_far_below_its_slot_at_rest_where_the_integral_alone_cannot():
    """A short cable (the campaign's 0.6-1.4 x): the robot hangs 0.8 m below the design drop at the
    hand-over. The admittance's integral is capped at its range (MAX_YIELD_M), so the plain warm
    start leaves the node-robot spring pulling it up; warm_rest_length puts the rest of the offset
    into the cable lift (the node-robot rest length) and the spring starts at rest."""
    plain = _robot1(FAULTS_GAINS)
    obs, ref = _hanging(plain, float(plain.design.radius_m[0]), rise_m=-0.8, tension_n=12.0)
    assert plain.warm_start(obs, ref, np.zeros(2)) == 0.0
    t = plain.compute(obs, ref).terms
    assert t["yield_m"] == pytest.approx(K.MAX_YIELD_M) and t["spring_robot"][2] > 8.0   # capped: pulled up
    tk = {"hold_position": True, "warm_handover": True, "warm_rest_length": True}
    m = make_mission(n=5, mass_kg=5.0, cable_m=2.02, ring_m=1.2, controller={"gains": FAULTS_GAINS, "takeoff": tk})
    c = DissipativeController(m, 1, build_plan(m, 1).design)
    lift = c.warm_start(obs, ref, np.zeros(2))
    w = c.compute(obs, ref).terms
    np.testing.assert_allclose(w["spring_robot"], 0.0, atol=1e-9)
    assert w["yield_m"] == pytest.approx(0.0, abs=1e-12) and w["l_i0"] == pytest.approx(w["l_i"], abs=1e-9)
    assert lift < -K.MAX_YIELD_M                                            # beyond the admittance's range
    assert lift == pytest.approx((float(c.design.l_i0_m[0]) - w["l_i"]) / float(c.params["yield_ratio"]), rel=1e-12)
    c.reset()                                                               # the lift is kept across resets
    assert float(c.params["l_i0_m"]) == pytest.approx(w["l_i"], abs=1e-9)


def test_warm_rest_length_is_refused_without_the_warm_handover():
    with pytest.raises(ValueError, match="warm_rest_length needs warm_handover"):
        TakeoffControl(hold_position=True, warm_rest_length=True)


def test_vz_band_pulls_a_climbing_robot_back_into_the_band_around_its_node_layer():
    """vz_band_m_s 0.5: a robot 0.8 m below its slot (the law asks +2.9 m/s^2) already climbing at
    0.6 m/s on a still reference gets (0 + 0.5 - 0.6) / VZ_BAND_TAU_S = -0.4 m/s^2 and its vertical
    hold integral waits (state `banded`; the horizontal one runs on); inside the band the law's own
    value passes; 0: off."""
    off, band = _robot1(FAULTS_GAINS), _robot1({**FAULTS_GAINS, "vz_band_m_s": 0.5})
    obs, ref = _hanging(off, float(off.design.radius_m[0]), rise_m=-0.8)
    obs.velocity_m_s = np.array([0.0, 0.0, 0.6])
    t_off = off.compute(obs, ref).terms
    assert t_off["acceleration_m_s2"][2] > 2.5 and not t_off["saturated"]
    t = band.compute(obs, ref).terms
    assert t["acceleration_m_s2"][2] == pytest.approx((0.5 - 0.6) / K.VZ_BAND_TAU_S, rel=1e-9)   # -0.4 m/s^2
    assert band.state["banded"][0]                                          # the vertical hold waits
    assert t["a_unsaturated"][2] == pytest.approx(t_off["a_unsaturated"][2], rel=1e-12)
    h, h_off = t["acceleration_m_s2"][:2], t_off["acceleration_m_s2"][:2]    # same direction; less thrust, less tilt room
    assert 0.0 < np.linalg.norm(h) <= np.linalg.norm(h_off) and float(h @ h_off) == pytest.approx(np.linalg.norm(h) * np.linalg.norm(h_off))
    obs, ref = _hanging(off, float(off.design.radius_m[0]), rise_m=0.0)    # at its slot, at rest
    off.reset(), band.reset()
    a0, a1 = off.compute(obs, ref).terms["acceleration_m_s2"], band.compute(obs, ref).terms["acceleration_m_s2"]
    assert abs(a0[2]) < 0.5 / K.VZ_BAND_TAU_S
    np.testing.assert_array_equal(a0, a1)
