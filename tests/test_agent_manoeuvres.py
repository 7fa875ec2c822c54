"""The agent's manoeuvres on their own: fly-clear ramp, hook-up point, fall reaction."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.manoeuvres import FallReaction, FlyClear, HookUp
from flightstack.plan import build_plan
from tests.pointmass import make_mission


@pytest.fixture(scope="module")
def plan():
    return build_plan(make_mission(n=4, cable_m=2.5, ring_m=1.4), 2)      # robot 2: due north, LiDAR 8 m


def test_fly_clear_mid_flight_leaves_the_others_perception_range(plan):
    here = np.array([3.0, 4.0, 5.0])
    c = FlyClear.away_from(plan, here, [0.0, 0.0, 1.0], mid_flight=True, t0_s=10.0)
    # out along (3, 4)/5 by range 8 + margin 3 = 11 m, 2 m up
    np.testing.assert_allclose(c.target_m, [3.0 + 6.6, 4.0 + 8.8, 7.0], atol=1e-12)
    span = math.hypot(11.0, 2.0)
    sp = c.setpoint(11.0)                                   # 1 s into the 1.5 m/s ramp
    np.testing.assert_allclose(sp.position_m, here + 1.5 / span * (c.target_m - here), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(sp.velocity_m_s), 1.5, rtol=1e-12)
    t_end = 10.0 + span / 1.5
    assert not c.arrived(t_end - 0.01, c.target_m)          # still ramping, even if already there
    assert c.arrived(t_end, c.target_m + [0.4, 0.0, 0.0])
    assert not c.arrived(t_end + 5.0, c.target_m + [0.6, 0.0, 0.0])
    np.testing.assert_array_equal(c.setpoint(t_end + 1.0).velocity_m_s, np.zeros(3))
    np.testing.assert_array_equal(c.hold().position_m, c.target_m)
    assert c.hold().velocity_m_s is None


def test_fly_clear_after_the_final_release_and_on_top_of_the_payload(plan):
    c = FlyClear.away_from(plan, [0.0, 0.0, 4.0], [0.0, 0.0, 1.0], mid_flight=False, t0_s=0.0)
    # right above the payload: out along the design bearing (north), FINAL_CLEAR_OUT_M = 3 m
    np.testing.assert_allclose(c.target_m, [0.0, 3.0, 6.0], atol=1e-12)


def test_hook_up_point_leaves_the_cable_ten_percent_to_spare(plan):
    h = HookUp(plan)
    pay = np.array([2.0, -1.0, 0.125])
    for here in ([2.0, 3.0, 2.0], [6.0, -1.0, 1.0], [2.0, -1.0, 5.0]):
        p = h.setpoint(here, pay).position_m
        hook, anchor = p - [0.0, 0.0, plan.design.hook_below_m], pay + [0.0, 0.0, plan.design.half_height_m]
        assert np.linalg.norm(hook - anchor) == pytest.approx(0.9 * 2.5, rel=1e-12)
        assert np.linalg.norm((p - pay)[:2]) == pytest.approx(1.4, rel=1e-12)   # design radius < 0.7 L
    np.testing.assert_allclose(h.setpoint([6.0, -1.0, 1.0], pay).position_m[:2], [3.4, -1.0], atol=1e-12)
    np.testing.assert_allclose(h.setpoint([2.0, -1.0, 5.0], pay).position_m[:2], [2.0, 0.4], atol=1e-12)  # bearing
    # a short cable: at most 0.7 L out
    short = HookUp(build_plan(make_mission(n=4, cable_m=1.5, ring_m=1.4), 1))
    assert np.linalg.norm(short.setpoint([5.0, 0.0, 1.0], np.zeros(3)).position_m[:2]) == pytest.approx(1.05)


def test_fall_reaction_needs_a_sustained_fast_descent_while_hooked():
    f = FallReaction(3.0)
    ts = np.round(np.arange(0.0, 0.5, 0.02), 6)
    fired = [t for t in ts if f.triggered(t, -3.5, hooked=True)]
    assert fired[0] == pytest.approx(0.2)
    f = FallReaction(3.0)
    assert not any(f.triggered(t, -3.5 if k % 5 else -2.0, hooked=True) for k, t in enumerate(ts))   # interrupted
    assert not any(FallReaction(3.0).triggered(t, -9.0, hooked=False) for t in ts)
    assert not any(FallReaction(None).triggered(t, -9.0, hooked=True) for t in ts)
    f = FallReaction(3.0)
    assert not f.triggered(0.0, -5.0, True) and not f.triggered(0.1, float("nan"), True)
    assert not f.triggered(0.25, -5.0, True)               # the NaN restarted the clock


def _takeoff_cfg(**kw):
    from mission.schema import TakeoffControl
    return TakeoffControl(hold_position=True, **kw)


def test_slot_takeoff_climbs_over_the_armed_point_and_hands_over():
    from flightstack.manoeuvres import SlotTakeoff
    tk = SlotTakeoff(_takeoff_cfg(), [1.0, 2.0, 0.05], 1.3, 1.3, None, 9.0, 0.02)
    sp = tk.setpoint(0.0, [1.0, 2.0, 0.05], 0.0, 0.1, engaged=False)      # not yet OFFBOARD: no take-off asked
    assert sp.position_m[2] == pytest.approx(0.05) and sp.velocity_m_s[2] == 0.0
    z = 0.05
    for k in range(200):                           # the robot closes 10 % of its error per tick
        sp = tk.setpoint(0.02 * k, [1.0, 2.0, z], 0.0, 0.1, engaged=True)
        assert sp.position_m[2] <= z + 0.3 + 1e-9 and sp.position_m[2] <= 1.3 + 1e-12
        np.testing.assert_array_equal(sp.position_m[:2], [1.0, 2.0])
        if tk.done:
            break
        z += 0.1 * (sp.position_m[2] - z)
    assert tk.done and abs(z - 1.3) < 0.15 and 40 < k < 120


def test_slot_takeoff_wind_integral_pushes_back_and_is_capped():
    from flightstack.manoeuvres import SlotTakeoff
    tk = SlotTakeoff(_takeoff_cfg(xy_p_1_s2=1.0, xy_i_1_s3=0.8), [0.0, 0.0, 0.05], 1.3, 1.3, None, 9.0, 0.02)
    for k in range(50):                            # 1 s held 0.5 m east of the armed point, airborne
        sp = tk.setpoint(0.02 * k, [0.5, 0.0, 1.0], 0.0, 0.1, engaged=True)
    assert sp.acceleration_m_s2[0] == pytest.approx(-1.0 * 0.5 - 0.8 * 0.5 * 1.0, rel=1e-9)
    assert sp.acceleration_m_s2[1] == 0.0 and math.isnan(sp.acceleration_m_s2[2])
    for k in range(50, 1000):
        sp = tk.setpoint(0.02 * k, [0.5, 0.0, 1.0], 0.0, 0.1, engaged=True)
    assert np.linalg.norm(sp.acceleration_m_s2[:2]) == pytest.approx(3.0)
    on_ground = SlotTakeoff(_takeoff_cfg(xy_p_1_s2=0.0), [0.0, 0.0, 0.05], 1.3, 1.3, None, 9.0, 0.02)
    for k in range(50):                            # on the ground: no wind-up
        sp = on_ground.setpoint(0.02 * k, [0.5, 0.0, 0.1], 0.0, 0.1, engaged=False)
    np.testing.assert_array_equal(sp.acceleration_m_s2[:2], [0.0, 0.0])


def test_slot_takeoff_pretension_holds_then_lifts_with_the_reference():
    from flightstack.manoeuvres import SlotTakeoff
    cfg = _takeoff_cfg(pretension_fraction=0.3, pretension_speed_m_s=0.1, handover_rise_m=0.3)
    tk = SlotTakeoff(cfg, [0.0, 0.0, 0.05], 1.3, 2.5, 3.0, 9.0, 0.02)
    z, t = 1.3, 5.0
    while tk.stage in ("climb", "pretension") and t < 9.0:      # at the take-off altitude: slack cable
        before = tk.stage
        sp = tk.setpoint(t, [0.0, 0.0, z], 0.0 if z < 1.5 else 5.0, 0.1, engaged=True)
        if before == tk.stage == "pretension":
            assert sp.velocity_m_s[2] == pytest.approx(0.1)
        z, t = sp.position_m[2], t + 0.02
    assert tk.stage == "hold" and 1.5 <= z < 1.52           # taut at 1.5 m: stopped within 2 ticks
    z_hold = tk.z_sp_m
    assert tk.setpoint(8.9, [0.0, 0.0, z], 5.0, 0.1, engaged=True).position_m[2] == z_hold
    for k in range(10):                            # slack again for 0.2 s: creeps up at 0.05 m/s
        sp = tk.setpoint(8.9, [0.0, 0.0, z], 0.0, 0.1, engaged=True)
    assert sp.velocity_m_s[2] == 0.05 and tk.stage == "hold" and z_hold < sp.position_m[2] < z_hold + 0.01
    for k in range(10):
        tk.setpoint(8.9, [0.0, 0.0, z], 5.0, 0.1, engaged=True)
    z_hold = tk.z_sp_m
    sp = tk.setpoint(9.0, [0.0, 0.0, z], 5.0, 0.1, engaged=True)        # the lift starts on the clock
    assert tk.stage == "lift" and sp.position_m[2] == z_hold
    sp = tk.setpoint(9.5, [0.0, 0.0, z], 5.0, 0.3, engaged=True)        # reference up 0.2 m
    assert sp.position_m[2] == pytest.approx(z_hold + 0.2) and not tk.done
    tk.setpoint(10.0, [0.0, 0.0, z], 5.0, 0.41, engaged=True)
    assert tk.done
    slack = SlotTakeoff(cfg, [0.0, 0.0, 0.05], 1.3, 1.6, 3.0, 9.0, 0.02)
    slack.stage, slack.z_sp_m = "pretension", 1.3
    for k in range(200):                           # never taut: the search stops at its top ...
        sp = slack.setpoint(5.0 + 0.02 * k, [0.0, 0.0, 1.5], 0.0, 0.1, engaged=True)
    assert slack.stage == "pretension" and sp.position_m[2] == pytest.approx(1.6)
    sp = slack.setpoint(9.0, [0.0, 0.0, 1.5], 0.0, 0.1, engaged=True)
    sp = slack.setpoint(9.5, [0.0, 0.0, 1.5], 0.0, 0.3, engaged=True)
    assert slack.stage == "lift" and sp.position_m[2] == pytest.approx(1.6 + 0.2)   # ... and lifts from there
