"""Both link implementations (pymavlink and MAVSDK) fly the same short sequence in real time
over UDP loopback: arm, takeoff, offboard acceleration, hold, land.

Until the simulated vehicle endpoint is wired in, the peer is a kinematic PX4 stand-in
(`KinematicPx4`, below) in a thread: PX4 SITL's port scheme (the autopilot sends first to the
companion's udpin port), PX4 custom modes, takeoff to MIS_TAKEOFF_ALT or param7 AMSL, switch
to HOLD at altitude, OFFBOARD refused without a setpoint stream, auto-disarm after landing.
"""
from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.link import open_link
from protocol import px4_modes
from sim.mavlink.transport import UdpTransport

SYSID = 2
HOME_ALT_M = 488.0
CM = px4_modes.custom_mode


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class KinematicPx4(threading.Thread):
    """A point-mass 'PX4' at 100 Hz wall clock; NED internally."""

    def __init__(self, remote_port: int, sysid: int = SYSID):
        super().__init__(daemon=True)
        self.tr = UdpTransport(0, remote_port, name="fake-px4")
        self.mav = M.MAVLink(self.tr, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.pos, self.vel, self.acc_sp = np.zeros(3), np.zeros(3), np.zeros(3)
        self.armed, self.mode, self.landed = False, CM(px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_LOITER), 1
        self.params = {"MIS_TAKEOFF_ALT": 2.5}
        self.target_down = 0.0
        self.last_sp_t = -math.inf
        self.type_masks: list[int] = []
        self.commands: list[int] = []
        self.stop_evt = threading.Event()

    def _ack(self, m, result):
        self.mav.command_ack_send(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())

    def _command(self, m, now):
        c = m.command
        self.commands.append((c, m.param1))
        if c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = m.param1 > 0.5
            self._ack(m, 0)
        elif c == M.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                return self._ack(m, M.MAV_RESULT_DENIED)
            alt = self.params["MIS_TAKEOFF_ALT"] if math.isnan(m.param7) else m.param7 - HOME_ALT_M
            self.target_down, self.mode, self.landed = -alt, CM(px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_TAKEOFF), 3
            self._ack(m, 0)
        elif c == M.MAV_CMD_DO_SET_MODE:
            main, sub = int(m.param2), int(m.param3)
            if main == px4_modes.MAIN_OFFBOARD and now - self.last_sp_t > 0.5:
                return self._ack(m, M.MAV_RESULT_DENIED)     # PX4: no offboard signal
            self.mode = CM(main, sub)
            self.target_down = self.pos[2]
            self._ack(m, 0)
        elif c == M.MAV_CMD_NAV_LAND:
            self.mode, self.landed = CM(px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_LAND), 4
            self._ack(m, 0)
        else:                                   # message intervals, requests, gripper: accepted
            self._ack(m, 0)

    def _receive(self, now):
        for m in self.mav.parse_buffer(self.tr.read()) or []:
            t = m.get_type()
            if t == "COMMAND_LONG":
                self._command(m, now)
            elif t == "SET_POSITION_TARGET_LOCAL_NED":
                self.type_masks.append(m.type_mask)
                self.last_sp_t = now
                if m.type_mask & 0x1C0 == 0:  # acceleration fields set
                    self.acc_sp = np.array([m.afx, m.afy, m.afz])
            elif t == "PARAM_SET":
                name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id
                self.params[name] = m.param_value
                self.mav.param_value_send(m.param_id.encode() if isinstance(m.param_id, str) else m.param_id,
                                          m.param_value, m.param_type, len(self.params), 0)

    def _integrate(self, dt):
        main, sub = px4_modes.split_custom_mode(self.mode)
        if not self.armed:
            self.vel[:] = 0
            return
        if main == px4_modes.MAIN_OFFBOARD:
            self.vel += np.nan_to_num(self.acc_sp) * dt
        elif sub == px4_modes.SUB_AUTO_TAKEOFF:
            self.vel = np.array([0, 0, -1.5 if self.pos[2] > self.target_down else 0.0])
            if self.pos[2] <= self.target_down:
                self.mode, self.landed = CM(px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_LOITER), 2
        elif sub == px4_modes.SUB_AUTO_LAND:
            self.vel = np.array([0.0, 0.0, 1.0])
            if self.pos[2] >= 0.0:
                self.pos[2], self.vel[:], self.armed, self.landed = 0.0, 0.0, False, 1
        else:                                   # HOLD: stop
            self.vel *= 0.8
        self.pos += self.vel * dt

    def run(self):
        t0 = time.monotonic()
        k = 0
        while not self.stop_evt.is_set():
            now = time.monotonic() - t0
            self._receive(now)
            self._integrate(0.01)
            ms = int(now * 1000)
            base = 1 | (128 if self.armed else 0)
            if k % 25 == 0:
                self.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, self.mode, 4)
                self.mav.extended_sys_state_send(0, self.landed)
                self.mav.sys_status_send(0, 0, M.MAV_SYS_STATUS_PREARM_CHECK, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0)
                self.mav.system_time_send(int((1.7e9 + now) * 1e6), ms)
                self.mav.home_position_send(473977420, 85455940, int(HOME_ALT_M * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
            if k % 2 == 0:
                self.mav.local_position_ned_send(ms, *self.pos, *self.vel)
                self.mav.attitude_quaternion_send(ms, 1, 0, 0, 0, 0, 0, 0)
                self.mav.highres_imu_send(int(now * 1e6), 0, 0, -9.80665, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
            k += 1
            time.sleep(max(0.0, t0 + k * 0.01 - time.monotonic()))
        self.tr.close()


def _wait(link, cond, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        link.poll(time.monotonic())
        if cond():
            return
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}; telemetry {link.telemetry}")


def _command(link, fn, *args, timeout_s=5.0, **kw):
    pc = fn(time.monotonic(), *args, **kw)
    _wait(link, lambda: pc.done, timeout_s, pc.name)
    assert pc.ok, pc
    return pc


def fly_sequence(link, px4):
    """arm, takeoff to 3 m, offboard acceleration east, hold, land; returns measurements."""
    t = link.telemetry
    _wait(link, lambda: t.armable and t.mode == "HOLD" and t.home_geodetic is not None, 10.0, "connection")
    _command(link, link.command_arm)
    _wait(link, lambda: t.armed, 2.0, "armed")
    _command(link, link.command_takeoff, altitude_m=3.0)
    _wait(link, lambda: t.mode == "HOLD" and t.position_m[2] > 2.9, 6.0, "takeoff to 3 m")
    takeoff_alt_m = float(t.position_m[2])
    for _ in range(10):                         # stream before switching (PX4 requirement)
        link.send_setpoint(time.monotonic(), acceleration_m_s2=(0.5, 0.0, 0.0))
        link.poll(time.monotonic())
        time.sleep(0.05)
    _command(link, link.command_offboard)
    t_end = time.monotonic() + 1.5
    while time.monotonic() < t_end:
        link.send_setpoint(time.monotonic(), acceleration_m_s2=(0.5, 0.0, 0.0))
        link.poll(time.monotonic())
        time.sleep(0.05)
    _wait(link, lambda: t.mode == "OFFBOARD", 1.0, "offboard mode")
    east_speed_m_s = float(t.velocity_m_s[0])
    _command(link, link.command_hold)
    _wait(link, lambda: t.mode == "HOLD", 1.0, "hold")
    _command(link, link.command_land)
    _wait(link, lambda: t.landed == "ON_GROUND" and not t.armed, 8.0, "landed and disarmed")
    return {"takeoff_alt_m": takeoff_alt_m, "east_speed_m_s": east_speed_m_s,
            "final_alt_m": float(t.position_m[2]), "masks": set(px4.type_masks)}


@pytest.mark.timeout(60)
@pytest.mark.parametrize("scheme", ["udpin", "mavsdk+udpin"])
def test_same_sequence_both_implementations(scheme):
    port = _free_udp_port()
    link = open_link(f"{scheme}://127.0.0.1:{port}", SYSID)
    px4 = KinematicPx4(port)
    px4.start()
    try:
        r = fly_sequence(link, px4)
        px4.stop_evt.set()              # the autopilot goes silent: heartbeat age must grow
        px4.join(2.0)
        t_lost = time.monotonic()
        _wait(link, lambda: link.heartbeat_age_s(time.monotonic()) > 1.0, 6.0, "link loss")
        r["loss_detect_s"] = time.monotonic() - t_lost
    finally:
        link.close()
        px4.stop_evt.set()
        px4.join(2.0)
    assert 2.9 < r["takeoff_alt_m"] < 3.3                    # param7 = 488 + 3 m AMSL, or MIS_TAKEOFF_ALT = 3
    assert 0.4 < r["east_speed_m_s"] < 1.5                    # 0.5 m/s^2 east for ~1.5-2 s, NED north/east swapped back
    assert abs(r["final_alt_m"]) < 0.05
    assert 3135 in r["masks"]                                 # acceleration-only setpoints
    assert r["loss_detect_s"] < 1.6                           # heartbeat age > 1 s soon after silence
    intervals = {int(p1) for c, p1 in px4.commands if c == M.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert {M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
            M.MAVLINK_MSG_ID_HIGHRES_IMU} <= intervals
    if scheme == "mavsdk+udpin":
        assert px4.params["MIS_TAKEOFF_ALT"] == pytest.approx(3.0)
        assert link.rate_results.get("imu") == "SUCCESS"


@pytest.mark.timeout(30)
def test_mavsdk_link_reports_missing_autopilot():
    port = _free_udp_port()
    link = open_link(f"mavsdk+udpin://127.0.0.1:{port}", 7, connect_timeout_s=0.5)
    try:
        deadline = time.monotonic() + 5.0
        while link.error is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "no autopilot with system id 7" in (link.error or "")
        pc = link.command_arm(0.0)
        assert pc.done and not pc.ok and "no autopilot" in pc.error
        link.poll(0.0)
        assert math.isinf(link.heartbeat_age_s(0.0))
    finally:
        link.close()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("scheme", ["udpin", "mavsdk+udpin"])
def test_denied_commands_map_to_mav_result(scheme):
    """Takeoff while disarmed is refused by the autopilot: MAV_RESULT_DENIED (2) from both
    implementations. OFFBOARD without a setpoint stream: the autopilot denies it (2) for the
    pymavlink link; MAVSDK refuses it itself before sending (FAILED (4), error NO_SETPOINT_SET)."""
    port = _free_udp_port()
    link = open_link(f"{scheme}://127.0.0.1:{port}", SYSID)
    px4 = KinematicPx4(port)
    px4.start()
    try:
        t = link.telemetry
        _wait(link, lambda: t.armable and t.home_geodetic is not None, 10.0, "connection")
        for fn in (link.command_offboard, link.command_takeoff):
            pc = fn(time.monotonic())
            _wait(link, lambda: pc.done, 5.0, pc.name)
            assert not pc.ok and not pc.timed_out, pc
            if scheme.startswith("mavsdk") and pc.name == "offboard":
                assert pc.result == M.MAV_RESULT_FAILED and pc.error == "NO_SETPOINT_SET"
            else:
                assert pc.result == M.MAV_RESULT_DENIED, pc
        assert px4.commands.count((M.MAV_CMD_DO_SET_MODE, 1.0)) == (0 if scheme.startswith("mavsdk") else 1)
        assert t.mode == "HOLD" and not t.armed
    finally:
        link.close()
        px4.stop_evt.set()
        px4.join(2.0)
