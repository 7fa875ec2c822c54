"""The same guidance sequence against real PX4 (SWARMLIFT_PX4, lockstep on swarmlift's world;
skipped without it) and against the simulated autopilot: the acknowledgements must match and
both must fly the reposition.

take off 3 m -> DO_CHANGE_SPEED 2 m/s -> DO_REPOSITION 4 m north (CHANGE_MODE flag) ->
DO_ORBIT r 3 m -> Hold. All COMMAND_LONG (param5/6 degrees, param7 AMSL), as Px4Client sends.
Measured (2026-12-20): acks identical (six ACCEPTED), reposition error PX4 0.10 m, ours 0.04 m.
The bundled PX4 is master shortly after v1.12; items where 1.14 (which this autopilot follows)
differs, e.g. DO_REPOSITION without the CHANGE_MODE flag, are not compared.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil

from protocol.frames import enu_to_geodetic
from protocol.px4_modes import decode_mode
from tests.test_px4_support import Px4Client, free_robot_mission, px4_runtime_or_skip, run_until

M = mavutil.mavlink
NAN = float("nan")
pytestmark = pytest.mark.timeout(900)


def _sequence(cmd, run, pos, mode, home):
    """cmd(command, *params) -> result; run(seconds, until=None) -> bool; pos() ENU truth;
    mode() PX4 mode name. Returns the results and measurements."""
    out = {"acks": []}
    run(2.0)
    for _ in range(10):                                 # PX4 refuses until its EKF is happy
        arm = cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if arm == M.MAV_RESULT_ACCEPTED:
            break
        run(1.0)
    out["acks"].append(arm)
    out["acks"].append(cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, home.alt_m + 3.0))
    assert run(25.0, lambda: mode() == "HOLD" and pos()[2] > 2.7), mode()
    run(2.0)
    out["acks"].append(cmd(M.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1))
    target = pos() + np.array([0.0, 4.0, 0.0])
    lat, lon, alt = enu_to_geodetic(target, home.lat_deg, home.lon_deg, home.alt_m)
    out["acks"].append(cmd(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, lon, alt))
    run(1.5)                                            # the mode is in the 1 Hz heartbeat
    out["rep_mode"] = mode()
    run(8.5)
    out["rep_err_m"] = float(np.linalg.norm(pos() - target))
    out["acks"].append(cmd(M.MAV_CMD_DO_ORBIT, 3.0, 1.0, 0, NAN, NAN, NAN, NAN))
    run(4.0)
    out["orbit_mode"] = mode()
    out["acks"].append(cmd(M.MAV_CMD_DO_SET_MODE, 1, 4, 3))         # AUTO.LOITER
    return out


def _fly_px4(rt):
    from sim.px4.session import Px4Sim
    mission = free_robot_mission(duration_s=120.0)
    with Px4Sim(mission, seed=3, px4=rt.root) as sim:
        c = Px4Client(sim.offboard_ports[0])
        try:
            assert run_until(sim, c, lambda: "HOME_POSITION" in c.last, 30.0)

            def cmd(command, *p):
                c.acks.clear()
                c.command(command, *p)
                run_until(sim, c, lambda: any(a.command == command for a in c.acks), 3.0)
                got = [a.result for a in c.acks if a.command == command]
                return got[-1] if got else None

            def run(s, until=None):
                ok = run_until(sim, c, until or (lambda: False), s)
                return ok if until is not None else True

            def mode():
                hb = c.last.get("HEARTBEAT")
                return decode_mode(hb.base_mode, hb.custom_mode) if hb is not None else "UNKNOWN"
            out = _sequence(cmd, run, lambda: sim.world.state().robot_pos_m[0].copy(), mode, mission.home)
            out["texts"] = list(c.texts)
            return out
        finally:
            c.close()


def _fly_sim():
    from guided_rig import Rig
    r = Rig()

    def mode():
        hb = r.heartbeat
        return decode_mode(hb.base_mode, hb.custom_mode) if hb is not None else "UNKNOWN"
    return _sequence(lambda command, *p: r.command(command, *p), lambda s, until=None: r.run(s, until=until),
                     r.pos, mode, r.home)


def test_guidance_acks_match_real_px4():
    rt = px4_runtime_or_skip()
    px4 = _fly_px4(rt)
    ours = _fly_sim()
    assert ours["acks"] == px4["acks"], (ours["acks"], px4["acks"])
    assert ours["rep_mode"] == px4["rep_mode"] == "HOLD"
    # Orbit: PX4 1.14 flies it without RC (ORBIT needs no manual control); the bundled 1.12-era
    # PX4 accepts the command, enters ORBIT and falls back at once to the RC-loss failsafe (Hold)
    assert ours["orbit_mode"] == "ORBIT" and px4["orbit_mode"] == "HOLD", px4["texts"][-6:]
    assert px4["rep_err_m"] < 0.5 and ours["rep_err_m"] < 0.5, (px4["rep_err_m"], ours["rep_err_m"])
    assert not any(math.isnan(a) for a in ours["acks"])
