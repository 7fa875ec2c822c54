"""Autopilot links (flightstack/link) against a small scripted PX4-like MAVLink peer.

The fake autopilot below speaks MAVLink 2 with pymavlink on the other end of a memory pipe (or
UDP loopback): it sends what PX4 sends (HEARTBEAT with PX4 custom modes, LOCAL_POSITION_NED,
ATTITUDE_QUATERNION, HIGHRES_IMU, SYSTEM_TIME, ...) and answers COMMAND_LONGs from a script.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from protocol import px4_modes
from protocol.constants import STANDARD_GRAVITY_M_S2 as GRAVITY_M_S2
from flightstack.link.pymavlink_link import PymavlinkLink, setpoint_type_mask
from protocol import frames
from protocol.transport import MemoryTransport
from tests.link_fakes import HOME, SYSID, FakePx4, _exchange, _pair


def test_position_velocity_are_ned_values_in_enu():
    px4, link = _pair()
    px4.heartbeat()
    px4.mav.local_position_ned_send(100, 1.5, -2.0, -7.25, 0.1, 0.2, -0.3)
    link.poll(0.0)
    np.testing.assert_allclose(link.telemetry.position_m, [-2.0, 1.5, 7.25])
    np.testing.assert_allclose(link.telemetry.velocity_m_s, [0.2, 0.1, 0.3], atol=1e-7)
    assert link.telemetry.t_s == 0.0 and link.connected


def test_quaternion_round_trip():
    rng = np.random.default_rng(4)
    px4, link = _pair()
    for _ in range(20):
        q_enu = rng.normal(size=4)
        q_enu /= np.linalg.norm(q_enu)
        q_ned = frames.quat_enu_flu_to_ned_frd(q_enu)
        px4.mav.attitude_quaternion_send(0, *q_ned, 0, 0, 0)
        link.poll(0.0)
        got = link.telemetry.quaternion_wxyz
        assert min(np.abs(got - q_enu).max(), np.abs(got + q_enu).max()) < 1e-6
    # level, nose north in NED/FRD == yaw +90 deg in ENU/FLU (nose along +y)
    px4.mav.attitude_quaternion_send(0, 1, 0, 0, 0, 0, 0, 0)
    link.poll(0.0)
    np.testing.assert_allclose(np.abs(link.telemetry.quaternion_wxyz), [math.sqrt(0.5), 0, 0, math.sqrt(0.5)], atol=1e-7)


def test_imu_acceleration_gravity_removed_in_enu():
    px4, link = _pair()
    px4.mav.attitude_quaternion_send(0, 1, 0, 0, 0, 0, 0, 0)
    px4.mav.highres_imu_send(0, 0.0, 0.0, -GRAVITY_M_S2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    link.poll(0.0)
    np.testing.assert_allclose(link.telemetry.acceleration_m_s2, 0.0, atol=1e-5)
    # rolled 30 deg right, hovering thrust tilted: specific force along body -z of magnitude g/cos
    roll = math.radians(30)
    px4.mav.attitude_quaternion_send(0, math.cos(roll / 2), math.sin(roll / 2), 0, 0, 0, 0, 0)
    px4.mav.highres_imu_send(0, 0.0, 0.0, -GRAVITY_M_S2 / math.cos(roll), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    link.poll(0.1)
    # roll right in NED accelerates east: ENU +x by g*tan(30 deg), no vertical acceleration
    np.testing.assert_allclose(link.telemetry.acceleration_m_s2, [GRAVITY_M_S2 * math.tan(roll), 0, 0], atol=1e-4)
    # the hand-rolled rotation agrees with scipy for arbitrary attitudes
    from scipy.spatial.transform import Rotation
    from flightstack.link.convert import imu_acceleration_enu
    rng = np.random.default_rng(1)
    for _ in range(50):
        q, f = rng.normal(size=4), rng.normal(size=3) * 5
        q /= np.linalg.norm(q)
        ref = frames.ned_to_enu(Rotation.from_quat([*q[1:], q[0]]).apply(f) + [0, 0, GRAVITY_M_S2])
        np.testing.assert_allclose(imu_acceleration_enu(q, f), ref, atol=1e-12)


@pytest.mark.parametrize("main,sub,name", [
    (px4_modes.MAIN_MANUAL, 0, "MANUAL"), (px4_modes.MAIN_POSCTL, 0, "POSCTL"),
    (px4_modes.MAIN_ALTCTL, 0, "ALTCTL"), (px4_modes.MAIN_OFFBOARD, 0, "OFFBOARD"),
    (px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_TAKEOFF, "TAKEOFF"),
    (px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_LOITER, "HOLD"),
    (px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_LAND, "LAND"),
    (px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_RTL, "RETURN_TO_LAUNCH"),
    (px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_READY, "READY"),
    (px4_modes.MAIN_STABILIZED, 0, "STABILIZED"), (px4_modes.MAIN_ACRO, 0, "ACRO"),
])
def test_px4_mode_decoding(main, sub, name):
    px4, link = _pair()
    px4.armed = main != px4_modes.MAIN_MANUAL
    px4.mode = px4_modes.custom_mode(main, sub)
    px4.heartbeat()
    link.poll(2.0)
    assert link.telemetry.mode == name
    assert link.telemetry.armed is px4.armed
    assert link.telemetry.heartbeat_t_s == 2.0 and link.heartbeat_age_s(2.5) == 0.5


def test_mode_table_agrees_with_the_simulated_autopilot():
    from sim.autopilot.api import PX4_CUSTOM_MODE, FlightMode
    expect = {FlightMode.MANUAL: "MANUAL", FlightMode.POSCTL: "POSCTL", FlightMode.TAKEOFF: "TAKEOFF",
              FlightMode.LOITER: "HOLD", FlightMode.LAND: "LAND", FlightMode.OFFBOARD: "OFFBOARD",
              FlightMode.ORBIT: "ORBIT", FlightMode.ALTCTL: "ALTCTL", FlightMode.MISSION: "MISSION",
              FlightMode.RTL: "RETURN_TO_LAUNCH"}
    for mode, word in PX4_CUSTOM_MODE.items():
        assert px4_modes.decode_mode(1, word) == expect[mode]
    assert px4_modes.decode_mode(0, PX4_CUSTOM_MODE[FlightMode.OFFBOARD]) == "UNKNOWN"


def test_status_messages():
    px4, link = _pair()
    px4.mav.extended_sys_state_send(0, M.MAV_LANDED_STATE_IN_AIR)
    px4.mav.system_time_send(1_700_000_000_123_456, 5000)
    px4.mav.sys_status_send(0, 0, M.MAV_SYS_STATUS_PREARM_CHECK | 1, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0)
    px4.mav.home_position_send(int(HOME[0] * 1e7), int(HOME[1] * 1e7), int(HOME[2] * 1000), 0, 0, 0,
                               [1, 0, 0, 0], 0, 0, 0)
    link.poll(10.0)
    t = link.telemetry
    assert t.landed == "IN_AIR" and t.armable
    assert t.gnss_time_us == 1_700_000_000_123_456
    assert link.gnss_time_s(10.5) == pytest.approx(1_700_000_000.623456, abs=1e-6)
    np.testing.assert_allclose(t.home_geodetic, HOME, atol=1e-7)
    px4.mav.sys_status_send(0, 0, 1, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0)   # prearm check failing
    px4.mav.statustext_send(M.MAV_SEVERITY_WARNING, b"Preflight Fail: ekf2 missing data")
    link.poll(11.0)
    assert not link.telemetry.armable
    assert list(link.status_texts) == [(11.0, "WARNING", "Preflight Fail: ekf2 missing data")]


def test_connect_requests_streams_and_heartbeats_at_1hz():
    px4, link = _pair()
    px4.heartbeat()
    for k in range(501):                    # 5 s at 100 Hz, autopilot heartbeat at 1 Hz
        if k % 100 == 0:
            px4.heartbeat()
        _exchange(px4, link, k * 0.01)
    intervals = {int(c.param1): c.param2 for c in px4.commands if c.command == M.MAV_CMD_SET_MESSAGE_INTERVAL}
    for mid in (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
        assert 0 < intervals[mid] <= 20000          # >= 50 Hz: the control rate
    assert intervals[M.MAVLINK_MSG_ID_HIGHRES_IMU] == 100_000          # 10 Hz: not a control input
    for mid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                M.MAVLINK_MSG_ID_VFR_HUD):
        assert intervals[mid] == -1                 # PX4 onboard streams the link never reads: off
    assert 100_000 <= intervals[M.MAVLINK_MSG_ID_SYSTEM_TIME] <= 1_000_000   # 1..10 Hz
    assert any(c.command == M.MAV_CMD_REQUEST_MESSAGE and c.param1 == M.MAVLINK_MSG_ID_HOME_POSITION
               for c in px4.commands)
    assert all(p.ok for p in link.stream_requests)
    n_req = len(link.stream_requests)
    px4.heartbeat()                                 # still in contact -> nothing new
    _exchange(px4, link, 5.05)
    assert len(link.stream_requests) == n_req and link.reconnects == 0
    px4.heartbeat()                                 # after 4 s of silence: a rebooted PX4 forgot them
    link.poll(9.1)
    assert len(link.stream_requests) == 2 * n_req and link.reconnects == 1
    hbs = [h for h in px4.of_type("HEARTBEAT") if h.get_srcSystem() == SYSID]
    assert len(hbs) == 6                            # t = 0, 1, ..., 5
    assert all(h.type == M.MAV_TYPE_ONBOARD_CONTROLLER and h.autopilot == M.MAV_AUTOPILOT_INVALID for h in hbs)
    assert hbs[0].get_srcSystem() == SYSID and hbs[0].get_srcComponent() == M.MAV_COMP_ID_ONBOARD_COMPUTER


def test_ack_in_progress_then_accepted():
    px4, link = _pair(command_timeout_s=0.5)
    px4.script[M.MAV_CMD_NAV_TAKEOFF] = [[M.MAV_RESULT_IN_PROGRESS]]
    pc = link.command_takeoff(0.0)
    _exchange(px4, link, 0.1)
    assert not pc.done and pc.result == M.MAV_RESULT_IN_PROGRESS and pc.progress == 50
    for t in (0.7, 1.5, 2.5):                       # beyond the 0.5 s ack timeout: still waiting, no re-send
        _exchange(px4, link, t)
    assert not pc.done and len(px4.commands) == 1
    px4.mav.command_ack_send(M.MAV_CMD_NAV_TAKEOFF, M.MAV_RESULT_ACCEPTED, 100, 0, SYSID, M.MAV_COMP_ID_ONBOARD_COMPUTER)
    link.poll(2.6)
    assert pc.done and pc.ok and pc.attempts == 1
    assert math.isnan(px4.commands[0].param7)       # no altitude -> NaN (MIS_TAKEOFF_ALT)


def test_timeout_after_retries_and_retry_then_ack():
    px4, link = _pair(command_timeout_s=0.5, command_retries=3)
    px4.script[M.MAV_CMD_COMPONENT_ARM_DISARM] = [[], [], [], [], [], [M.MAV_RESULT_DENIED]]
    pc = link.command_arm(0.0)
    t = 0.0
    while not pc.done and t < 5.0:
        t = round(t + 0.01, 2)
        _exchange(px4, link, t)
    assert pc.timed_out and pc.result is None and not pc.ok
    assert pc.attempts == 4 and t == pytest.approx(2.0)
    assert [c.confirmation for c in px4.commands] == [0, 1, 2, 3]
    # next command: first copy lost, the retry is answered
    pc2 = link.command_arm(t, force=True)
    for k in range(1, 80):
        _exchange(px4, link, t + k * 0.01)
    assert pc2.done and pc2.attempts == 2 and pc2.result == M.MAV_RESULT_DENIED and not pc2.timed_out
    assert px4.commands[-1].param1 == 1 and px4.commands[-1].param2 == 21196


def test_same_command_id_queues_and_matches_in_order():
    px4, link = _pair()
    px4.script[M.MAV_CMD_DO_SET_MODE] = [[M.MAV_RESULT_ACCEPTED], [M.MAV_RESULT_TEMPORARILY_REJECTED]]
    off = link.command_offboard(0.0)
    hold = link.command_hold(0.0)
    assert len([m for m in link.commands._queues[M.MAV_CMD_DO_SET_MODE]]) == 2
    px4.pump()
    assert len(px4.commands) == 1                   # the hold waits for the offboard ack
    for t in (0.01, 0.02, 0.03):
        _exchange(px4, link, t)
    assert off.ok and hold.done and hold.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    (c1, c2) = px4.commands
    assert (c1.param1, c1.param2, c1.param3) == (1, px4_modes.MAIN_OFFBOARD, 0)
    assert (c2.param1, c2.param2, c2.param3) == (1, px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_LOITER)
    # an ack nobody waits for, and one addressed to another component, are ignored
    px4.mav.command_ack_send(M.MAV_CMD_NAV_LAND, 0, 0, 0, SYSID, M.MAV_COMP_ID_ONBOARD_COMPUTER)
    link.poll(0.05)
    assert link.commands.unmatched_acks == 1
    land = link.command_land(0.1)
    px4.mav.command_ack_send(M.MAV_CMD_NAV_LAND, 0, 0, 0, SYSID, 42)
    link.poll(0.11)
    assert not land.done


def test_takeoff_altitude_is_amsl_and_gripper_params():
    px4, link = _pair()
    early = link.command_takeoff(0.0, altitude_m=5.0)
    assert early.done and early.error and not early.ok     # home unknown: refuse, clearly
    px4.mav.home_position_send(int(HOME[0] * 1e7), int(HOME[1] * 1e7), int(HOME[2] * 1000), 0, 0, 0,
                               [1, 0, 0, 0], 0, 0, 0)
    link.poll(0.0)
    pcs = [link.command_takeoff(0.0, altitude_m=5.0), link.command_gripper(0.0, release=True),
           link.command_land(0.0)]
    for t in (0.01, 0.02, 0.03):
        _exchange(px4, link, t)
    pcs.append(link.command_gripper(0.1, release=False))
    _exchange(px4, link, 0.11)
    assert all(p.ok for p in pcs)
    by_cmd = {}
    for c in px4.commands:
        by_cmd.setdefault(c.command, []).append(c)
    assert by_cmd[M.MAV_CMD_NAV_TAKEOFF][0].param7 == pytest.approx(493.0)
    assert [(c.param1, c.param2) for c in by_cmd[M.MAV_CMD_DO_GRIPPER]] == [(1, 0), (1, 1)]
    assert all(c.target_system == SYSID and c.target_component == 1 for c in px4.commands)


@pytest.mark.parametrize("kw,mask", [
    (dict(acceleration_m_s2=(0.1, 0.2, 0.3)), 3135),
    (dict(position_m=(1, 2, 3), velocity_m_s=(0, 0, 0), acceleration_m_s2=(0, 0, 0), yaw_rad=0.0), 2048),
    (dict(position_m=(1, 2, 3), velocity_m_s=(0, 0, 0), acceleration_m_s2=(0, 0, 0)), 3072),
    (dict(position_m=(1, 2, 3), yaw_rad=0.0), 2552),
    (dict(position_m=(1, 2, 3)), 3576),
    (dict(velocity_m_s=(1, 0, 0), yaw_rate_rad_s=0.5), 1479),
    (dict(position_m=(1, 2, float("nan")), velocity_m_s=(float("nan"), float("nan"), -1.0)), 3548),
    (dict(position_m=(1, float("nan"), 3)), 3577),    # ENU y missing = NED x missing (bit 1)
])
def test_setpoint_type_masks(kw, mask):
    assert setpoint_type_mask(**kw) == mask
    px4, link = _pair()
    link.send_setpoint(1.0, **kw)
    px4.pump()
    (sp,) = px4.of_type("SET_POSITION_TARGET_LOCAL_NED")
    assert sp.type_mask == mask and sp.coordinate_frame == M.MAV_FRAME_LOCAL_NED
    assert (sp.target_system, sp.target_component) == (SYSID, 1)


def test_setpoint_values_are_converted_to_ned():
    px4, link = _pair()
    link.send_setpoint(0.0, position_m=(1.0, 2.0, 3.0), velocity_m_s=(0.5, -0.5, 1.0),
                       acceleration_m_s2=(0.1, 0.2, -0.3), yaw_rad=0.0, yaw_rate_rad_s=0.2)
    link.send_setpoint(0.25, acceleration_m_s2=(0.0, 0.0, 1.0))
    px4.pump()
    a, b = px4.of_type("SET_POSITION_TARGET_LOCAL_NED")
    np.testing.assert_allclose([a.x, a.y, a.z, a.vx, a.vy, a.vz, a.afx, a.afy, a.afz],
                               [2, 1, -3, -0.5, 0.5, -1, 0.2, 0.1, 0.3], atol=1e-6)
    assert a.yaw == pytest.approx(math.pi / 2) and a.yaw_rate == pytest.approx(-0.2)
    assert b.afz == pytest.approx(-1.0) and math.isnan(b.x) and b.time_boot_ms == 250


def test_garbage_bytes_never_raise():
    rng = np.random.default_rng(7)
    vehicle_end, peer_end = MemoryTransport.pair()
    px4 = FakePx4(vehicle_end)
    link = PymavlinkLink(peer_end, SYSID)
    for k in range(200):
        vehicle_end.write(rng.integers(0, 256, size=int(rng.integers(1, 300)), dtype=np.uint8).tobytes())
        if k % 3 == 0:                      # fake frame starts with absurd lengths and flags
            vehicle_end.write(bytes([0xFD, 255, 0xFF, 0, 0, SYSID, 1, 0, 0, 0]))
            vehicle_end.write(bytes([0xFE, 9, 0, SYSID, 1, 0]))
        px4.mav.local_position_ned_send(k, float(k), 0, 0, 0, 0, 0)
        link.poll(k * 0.01)
    assert link.stats["bad_packets"] > 50
    px4.mav.local_position_ned_send(1000, 4.0, 5.0, -6.0, 0, 0, 0)
    for k in range(3):                     # resynchronised after the junk
        px4.mav.local_position_ned_send(1000, 4.0, 5.0, -6.0, 0, 0, 0)
        link.poll(3.0)
    np.testing.assert_allclose(link.telemetry.position_m, [5.0, 4.0, 6.0])
    # messages from another system are not our autopilot
    other = M.MAVLink(vehicle_end, srcSystem=SYSID + 1, srcComponent=1)
    other.local_position_ned_send(0, 100.0, 0, 0, 0, 0, 0)
    link.poll(3.1)
    np.testing.assert_allclose(link.telemetry.position_m, [5.0, 4.0, 6.0])


def test_signing_accepts_same_key_rejects_others():
    key = bytes(range(32))
    px4, link = _pair(signing_key=key, signing_timestamp=10, px4_key=key)
    px4.heartbeat()
    px4.mav.local_position_ned_send(0, 1.0, 2.0, 3.0, 0, 0, 0)
    link.poll(0.0)
    assert link.connected and link.telemetry.position_m[2] == pytest.approx(-3.0)
    px4.pump()
    assert px4.mav.signing.goodsig_count >= 1 and px4.mav.signing.badsig_count == 0
    # a peer with a wrong key, and an unsigned one, are both rejected
    for bad_key in (bytes(32), None):
        vehicle_end, peer_end = MemoryTransport.pair()
        intruder = FakePx4(vehicle_end, signing_key=bad_key)
        link2 = PymavlinkLink(peer_end, SYSID, signing_key=key, signing_timestamp=10)
        intruder.heartbeat()
        intruder.mav.local_position_ned_send(0, 1.0, 2.0, 3.0, 0, 0, 0)
        link2.poll(0.0)
        assert not link2.connected and np.isnan(link2.telemetry.position_m).all()
        assert link2.stats["bad_packets"] == 2 and link2.stats["messages"] == 0
    with pytest.raises(ValueError):
        PymavlinkLink(MemoryTransport.pair()[1], SYSID, signing_key=b"short")
    # signing_timestamp=0 adopts the vehicle's clock from its first good message
    px4, link = _pair(signing_key=key, signing_timestamp=0, px4_key=key)
    px4.mav.signing.timestamp = 10 ** 12
    px4.heartbeat()
    link.poll(0.0)
    assert link.connected and link.mav.signing.timestamp >= 10 ** 12
    link.command_hold(0.1)
    px4.pump()
    assert px4.commands and px4.mav.signing.badsig_count == 0


def test_own_state_older_than_the_newest_applied_is_dropped_as_reordered():
    px4, link = _pair()
    px4.heartbeat()
    px4.mav.local_position_ned_send(500, 1.0, 0, 0, 0, 0, 0)
    link.poll(0.0)
    px4.mav.local_position_ned_send(480, 9.0, 0, 0, 0, 0, 0)       # late: held back on the link
    px4.mav.attitude_quaternion_send(500, 1, 0, 0, 0, 0, 0, 0)
    link.poll(0.02)
    assert link.telemetry.position_m[1] == pytest.approx(1.0) and link.stale_samples == 1
    px4.mav.local_position_ned_send(500, 2.0, 0, 0, 0, 0, 0)       # a duplicate time: applied
    link.poll(0.04)
    assert link.telemetry.position_m[1] == pytest.approx(2.0)
    px4.mav.local_position_ned_send(20, 3.0, 0, 0, 0, 0, 0)        # rebooted? no: 480 ms back is reordered
    link.poll(0.06)
    assert link.telemetry.position_m[1] == pytest.approx(2.0) and link.stale_samples == 2
    link._newest_ms[M.MAVLINK_MSG_ID_LOCAL_POSITION_NED] = 20_000   # the autopilot rebooted: far older
    px4.mav.local_position_ned_send(40, 4.0, 0, 0, 0, 0, 0)
    link.poll(0.08)
    assert link.telemetry.position_m[1] == pytest.approx(4.0)
