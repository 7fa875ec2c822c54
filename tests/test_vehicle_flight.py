"""The autopilot flying in the real world (sim/world.py: PyBullet bodies, motor lag, drag, cables):
takeoff to MIS_TAKEOFF_ALT and hold, HTE convergence, acceleration-setpoint following,
offboard-loss failsafe timing, land and auto-disarm, and a 2 kg payload hanging on a cable
(a cable share) carried without steady altitude error by the HTE and the velocity integrator.

One lockstep flight of two robots (recorded once by a module fixture):
robot 1 alone (cable unhooked), robot 2 hooked to a 2 kg payload by a 2.02 m cable."""
from __future__ import annotations


import numpy as np
import pytest

from mission.loader import parse_mission
from sim.autopilot.api import CommandResult, FlightMode, LandedState, OffboardSetpoint
from sim.world import World

HOOKED_ALT_M = 4.5
TICK_S = 0.004


def _mission():
    return parse_mission({
        "name": "vehicle_flight", "seed": 11,
        "payload": {"mass_kg": 2.0, "size_m": [0.2, 0.2, 0.2], "start_m": [20.0, 0.0, 0.0]},
        "robots": {"list": [{"start_m": [0.0, 0.0, 0.0], "attached": False},
                            {"start_m": [20.6, 0.0, 0.0], "attached": True, "cable_length_m": 2.02}]},
        "world": {"wind": {"speed_m_s": 0.0, "turbulence": "none"}},
    })


@pytest.fixture(scope="module")
def flight():
    w = World(_mission(), seed=11)
    b = w.autopilot
    r = {"g": w.mission.world.gravity_m_s2, "mass": w.robot_mass_kg.copy(),
         "max_thrust": w.rotors.max_rotor_thrust_n() * 4.0}
    acc = OffboardSetpoint(acceleration_m_s2=(0.5, 0.0, 0.0))
    st = {"stream": False, "landed_t": None, "disarmed_t": None}
    log = []

    def run(seconds, record=False):
        for _ in range(int(round(seconds / TICK_S))):
            w.step(w.ap_every)
            t = w.t_s
            if st["stream"]:
                b.set_offboard_setpoint(0, acc, t)
            if st["landed_t"] is None and b.mode[0] == FlightMode.LAND and b.landed_state[0] == LandedState.ON_GROUND:
                st["landed_t"] = t
            if st["disarmed_t"] is None and st["landed_t"] is not None and not b.armed[0]:
                st["disarmed_t"] = t
            if record:
                s = w.state()
                log.append((t, s.robot_pos_m.copy(), s.tension_n.copy()))

    r["arm_before_estimate"] = b.arm(0)          # no estimate before the first autopilot tick
    run(0.1)
    r["arm"] = [b.arm(0), b.arm(1)]
    r["takeoff"] = [b.takeoff(0, None), b.takeoff(1, HOOKED_ALT_M)]
    run(14.0)
    r["mode_after_takeoff"] = b.mode.copy()
    run(4.0, record=True)
    r["z_hold"] = np.array([p[:, 2] for _, p, _ in log])
    r["xy_hold_err"] = max(float(np.max(np.abs(p[:, :2] - np.array([[0.0, 0.0], [20.6, 0.0]])))) for _, p, _ in log)
    r["tension_hold"] = np.array([tn for _, _, tn in log])
    r["hover"] = b.hover_thrust.copy()
    r["vel_int_z"] = b.pos_ctl.vel_int[:, 2].copy()
    # Offboard acceleration 0.5 m/s^2 east.
    st["stream"] = True
    run(0.2)
    r["offboard"] = b.set_mode(0, FlightMode.OFFBOARD)
    v0 = w.state().robot_vel_m_s[0].copy()
    run(0.5)
    v_half = w.state().robot_vel_m_s[0, 0]
    run(1.5)
    r["dv"] = w.state().robot_vel_m_s[0] - v0
    r["acc_slope"] = (w.state().robot_vel_m_s[0, 0] - v_half) / 1.5
    r["last_sp_t"] = float(b.commander.stream.t_last[0])
    st["stream"] = False
    run(1.5)
    r["lost_t"], r["mode_after_loss"] = float(b.commander.failsafe_t[0]), int(b.mode[0])
    run(3.0)
    r["speed_after_brake"] = float(np.linalg.norm(w.state().robot_vel_m_s[0]))
    r["land"] = b.land(0)
    run(12.0)
    s = w.state()
    r["end_z"], r["end_armed"], r["end_landed"] = s.robot_pos_m[0, 2], bool(b.armed[0]), int(b.landed_state[0])
    r["landed_t"], r["disarmed_t"] = st["landed_t"], st["disarmed_t"]
    r["collisions"] = w.collisions
    w.close()
    return r


def test_takeoff_hold_and_hover_thrust(flight):
    r = flight
    assert r["arm_before_estimate"] == CommandResult.DENIED
    assert r["arm"] == [CommandResult.ACCEPTED] * 2 and r["takeoff"] == [CommandResult.ACCEPTED] * 2
    assert np.all(r["mode_after_takeoff"] == FlightMode.LOITER)
    z = r["z_hold"]
    assert np.max(np.abs(z[:, 0] - 2.5)) < 0.1               # MIS_TAKEOFF_ALT, still air
    assert r["xy_hold_err"] < 0.2
    # HTE converged: hover thrust times full thrust equals the weight within 1 %.
    weight = r["mass"][0] * r["g"]
    assert r["hover"][0] * r["max_thrust"][0] == pytest.approx(weight, rel=0.01)
    assert abs(r["vel_int_z"][0]) < 0.2


def test_hanging_two_kilograms_no_steady_altitude_error(flight):
    r = flight
    z = r["z_hold"][:, 1]
    assert abs(np.mean(z) - HOOKED_ALT_M) < 0.05, np.mean(z)     # no steady error
    assert np.max(np.abs(z - HOOKED_ALT_M)) < 0.15
    tension = r["tension_hold"][:, 1]
    assert np.mean(tension) == pytest.approx(2.0 * r["g"], rel=0.05)   # the payload hangs from it
    # 4 s after the take-off that lifted it (PX4's hover-thrust filter learns a load with a ~8 s
    # time constant) the HTE carries most of the cable share and the vertical integrator the rest
    # (measured: 94.9 % and 0.52 m/s^2); together they carry the weight.
    loaded = (r["mass"][1] + 2.0) * r["g"]
    assert 0.92 * loaded < r["hover"][1] * r["max_thrust"][1] < 1.01 * loaded
    assert 0.0 < r["vel_int_z"][1] < 1.0
    assert (1.0 + r["vel_int_z"][1] / r["g"]) * r["hover"][1] * r["max_thrust"][1] == pytest.approx(loaded, rel=0.01)


def test_acceleration_setpoint_failsafe_land_disarm(flight):
    r = flight
    assert r["offboard"] == CommandResult.ACCEPTED
    # 0.5 m/s^2 east for 2 s: ~1 m/s. PX4 acceleration setpoints are feed-forward only, so the
    # tilt lag (~0.15 s) and the drag (~0.07 m/s^2 at 1 m/s) are not compensated: 0.87 m/s seen.
    assert 0.85 < r["dv"][0] < 1.0, r["dv"]
    assert r["acc_slope"] == pytest.approx(0.5, rel=0.1)          # after the tilt is set
    assert abs(r["dv"][1]) < 0.1 and abs(r["dv"][2]) < 0.2
    assert r["mode_after_loss"] == FlightMode.LOITER
    assert 1.0 < r["lost_t"] - r["last_sp_t"] <= 1.0 + TICK_S + 1e-9      # COM_OF_LOSS_T, within a tick
    assert r["speed_after_brake"] < 0.15
    assert r["land"] == CommandResult.ACCEPTED
    assert r["end_z"] < 0.2 and not r["end_armed"] and r["end_landed"] == LandedState.ON_GROUND
    assert r["disarmed_t"] - r["landed_t"] == pytest.approx(2.0, abs=2 * TICK_S)   # COM_DISARM_LAND
    assert r["collisions"] == 0
