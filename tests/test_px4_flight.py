"""Real PX4 (SWARMLIFT_PX4) flies swarmlift's airframe in lockstep: a pymavlink client on the
offboard port waits for a home position (EKF2 converged on our GPS/mag/baro), arms, takes off
to 2.5 m (NAV_TAKEOFF param7 = home AMSL + 2.5), holds (PX4 switches AUTO_TAKEOFF -> hold),
lands and PX4 disarms itself."""
from __future__ import annotations

import numpy as np
from pymavlink import mavutil

from protocol.px4_modes import decode_mode
from sim.airframe import load_airframe
from sim.px4.params import swarmlift_params
from sim.px4.session import Px4Sim
from tests.test_px4_support import Px4Client, free_robot_mission, pid_running, px4_runtime_or_skip, run_until

M = mavutil.mavlink
NAN = float("nan")


def _armed(c: Px4Client) -> bool:
    hb = c.last.get("HEARTBEAT")
    return hb is not None and bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


def test_px4_takeoff_hold_land():
    rt = px4_runtime_or_skip()
    takeoff_alt = 2.5
    assert {p.name: p.value for p in swarmlift_params(load_airframe("quadrotor"))}["MIS_TAKEOFF_ALT"] < takeoff_alt
    with Px4Sim(free_robot_mission(), seed=3, px4=rt.root) as sim:
        c = Px4Client(sim.offboard_ports[0])
        mode = lambda: decode_mode(c.last["HEARTBEAT"].base_mode, c.last["HEARTBEAT"].custom_mode)
        try:
            z0 = sim.world.state().robot_pos_m[0, 2]
            assert run_until(sim, c, lambda: "HOME_POSITION" in c.last, 30.0), "no home position (EKF2) in 30 s"
            for _ in range(5):
                c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                if run_until(sim, c, lambda: _armed(c), 1.0):
                    break
            assert _armed(c), f"PX4 refused to arm: {c.texts[-5:]}"
            home_amsl = c.last["HOME_POSITION"].altitude * 1e-3
            c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, home_amsl + takeoff_alt)   # param7: AMSL
            t_cmd = sim.t_s
            height = lambda: sim.world.state().robot_pos_m[0, 2] - z0
            assert run_until(sim, c, lambda: height() > takeoff_alt - 0.3, 20.0), f"climbed to {height():.2f} m only"
            climb_s = sim.t_s - t_cmd
            assert run_until(sim, c, lambda: mode() == "HOLD", 10.0), f"PX4 stayed in {mode()} after the take-off"
            hold = []
            end = sim.t_s + 5.0
            while sim.t_s < end:
                sim.step()
                c.pump()
                hold.append(sim.world.state().robot_pos_m[0].copy())
            hold = np.array(hold)
            assert np.abs(hold[:, 2] - z0 - takeoff_alt).max() < 0.5          # within 0.5 m of 2.5 m
            assert np.ptp(hold[:, 0]) < 0.3 and np.ptp(hold[:, 1]) < 0.3       # holds position
            assert 3.0 < climb_s < 15.0                                        # MPC_TKO_SPEED 1.5 m/s + ramp
            c.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)
            assert run_until(sim, c, lambda: not _armed(c), 30.0), "still armed 30 s after LAND"
            assert abs(sim.world.state().robot_pos_m[0, 2] - z0) < 0.05       # on its feet again
            sim.step(5)                                  # the actuator message trails the heartbeat
            assert not sim.bridge.armed[0] and np.all(sim.links[0].controls[:4] == 0.0)
            assert all(pid_running(p) for p in sim.pids)
        finally:
            c.close()


def test_three_px4_instances_take_off_and_land_together():
    """Three robots, three PX4 instances in one lockstep: each takes off to 2.5 m and lands."""
    from mission import MISSION_DIR
    from mission.loader import parse_mission, read_yaml
    rt = px4_runtime_or_skip()
    d = read_yaml(MISSION_DIR / "hover_short.yaml")
    d["robots"] = {"count": 3, "ring_radius_m": 2.5, "defaults": {"attached": False}}
    with Px4Sim(parse_mission(d), seed=3, px4=rt.root) as sim:
        assert sorted(set(sim.instance_numbers)) == sim.instance_numbers and len(sim.pids) == 3
        cs = [Px4Client(p) for p in sim.offboard_ports]
        try:
            def until(pred, s):
                end = sim.t_s + s
                while sim.t_s < end:
                    sim.step()
                    for c in cs:
                        c.pump()
                    if pred():
                        return True
                return False
            assert until(lambda: all("HOME_POSITION" in c.last for c in cs), 30.0)
            assert [c.last["HEARTBEAT"].get_srcSystem() for c in cs] == [1, 2, 3]   # MAV_SYS_ID = robot
            for _ in range(5):
                for c in cs:
                    if not _armed(c):
                        c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                if until(lambda: all(_armed(c) for c in cs), 1.0):
                    break
            assert all(_armed(c) for c in cs)
            z0 = sim.world.state().robot_pos_m[:, 2].copy()
            for c in cs:
                c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, c.last["HOME_POSITION"].altitude * 1e-3 + 2.5)
            until(lambda: False, 15.0)
            assert np.abs(sim.world.state().robot_pos_m[:, 2] - z0 - 2.5).max() < 0.5
            for c in cs:
                c.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)
            assert until(lambda: not any(_armed(c) for c in cs), 30.0)
            assert sim.world.collisions == 0
        finally:
            for c in cs:
                c.close()
