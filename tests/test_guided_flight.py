"""Ground-station guidance against the simulated vehicle, lockstep, raw pymavlink (tests/guided_rig.py):
DO_REPOSITION (goto), DO_CHANGE_SPEED, DO_ORBIT, SET_ATTITUDE_TARGET (attitude and body rates),
SET_POSITION_TARGET_GLOBAL_INT, and their refusals, with PX4's acknowledgements.

One flight (module fixture, ~60 s simulated): take off to 5 m, refuse bad repositions, fly a
reposition at the default cruise speed and one after DO_CHANGE_SPEED 2 m/s, orbit, refuse an
orbit speed the task cannot fly (the vehicle holds), Hold, attitude offboard (hover, pitch,
roll, yaw rate), a global-position offboard leg, POSCTL / ALTCTL refused without manual control
and flown with a MANUAL_CONTROL joystick, its loss. Motion is measured on ground truth.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from guided_rig import Rig, M
from protocol import px4_modes
from protocol.offboard import POSITION_ONLY
from sim.autopilot.api import FlightMode

pytestmark = pytest.mark.timeout(600)
ALT_M = 5.0
CRUISE_DEFAULT = 5.0      # MPC_XY_CRUISE
ORBIT_R, ORBIT_V = 3.0, 2.0


def q_ned(roll, pitch, yaw):
    """FRD-in-NED quaternion (w, x, y, z) of Euler angles (rad)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy]


def _speed_on_leg(rig, target, seconds):
    """(final error, cruise speed: the median horizontal speed of the samples above 70 % of the
    peak, the peak speed)."""
    speeds = []
    rig.run(seconds, each=lambda: speeds.append(float(np.hypot(*rig.vel()[:2]))))
    peak = max(speeds)
    return (float(np.linalg.norm(rig.pos() - target)), float(np.median([s for s in speeds if s > 0.7 * peak])),
            peak)


@pytest.fixture(scope="module")
def flight():
    r = Rig()
    out = {}
    r.take_off(ALT_M)
    p0 = r.pos()
    # --- refusals: the vehicle stays where it is ---------------------------------------------
    lat, lon, alt = r.geo(p0 + np.array([0.0, 10.0, 0.0]))
    gi = M.MAV_FRAME_GLOBAL_INT
    out["rep_no_flag"] = r.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, int(lat * 1e7), int(lon * 1e7), alt,
                                   frame=gi)
    out["rep_bad_lat"] = r.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, int(95 * 1e7), int(lon * 1e7), alt,
                                   frame=gi)
    out["rep_bad_frame"] = r.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, int(lat * 1e7), int(lon * 1e7),
                                     alt, frame=M.MAV_FRAME_LOCAL_NED)
    out["rep_long_bad_lon"] = r.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat, 200.0, alt)
    r.run(1.0)
    out["moved_after_refusals_m"] = float(np.linalg.norm(r.pos() - p0))
    # --- goto at the default cruise speed (COMMAND_INT, relative altitude) -------------------
    t1 = p0 + np.array([8.0, 16.0, 1.0])
    lat, lon, _ = r.geo(t1)
    out["rep1"] = r.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, int(lat * 1e7), int(lon * 1e7),
                            t1[2], frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    out["rep1_mode"] = int(r.bank.mode[0])
    out["rep1_err_m"], out["rep1_speed"], out["rep1_peak"] = _speed_on_leg(r, t1, 10.0)
    # --- change speed, goto back (COMMAND_LONG, AMSL) -----------------------------------------
    out["speed_ack"] = r.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1)
    t2 = t1 + np.array([0.0, -12.0, 0.0])
    lat, lon, alt = r.geo(t2)
    out["rep2"] = r.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat, lon, alt)
    out["rep2_err_m"], out["rep2_speed"], out["rep2_peak"] = _speed_on_leg(r, t2, 9.0)
    out["speed_reset_ack"] = r.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, -1, -1)
    # --- orbit: centre 3 m east of the vehicle, clockwise 2 m/s, face the centre --------------
    c = r.pos() + np.array([ORBIT_R, 0.0, 0.0])
    lat, lon, _ = r.geo(c)
    out["orbit"] = r.command(M.MAV_CMD_DO_ORBIT, ORBIT_R, ORBIT_V, 0, math.nan, lat, lon, math.nan)
    log = []
    r.run(14.0, each=lambda: log.append((r.t, *(r.pos() - c), r.yaw_enu())))
    out["orbit_mode"] = int(r.bank.mode[0])
    out["orbit_hb"] = px4_modes.split_custom_mode(r.heartbeat.custom_mode)
    out["orbit_log"] = np.array(log)
    # --- an orbit speed the task cannot fly (v^2 >= MPC_ACC_HOR r): accepted, the vehicle stops
    out["orbit_fast"] = r.command(M.MAV_CMD_DO_ORBIT, ORBIT_R, 15.0, 0, math.nan, math.nan, math.nan, math.nan)
    r.run(4.0)
    out["orbit_fast_speed"] = float(np.linalg.norm(r.vel()))
    out["hold"] = r.set_mode(*px4_modes.HOLD)
    r.run(2.0)
    # --- attitude offboard ----------------------------------------------------------------------
    hover = float(r.bank.hover_thrust[0])
    sp = {"mask": 0b0000_0111, "q": q_ned(0, 0, 0), "thrust": hover, "rates": (0.0, 0.0, 0.0)}

    def stream():
        r.tx.set_attitude_target_send(0, 1, 1, sp["mask"], sp["q"], *sp["rates"], sp["thrust"])
    r.run(0.5, each=stream)
    out["att_offboard"] = r.set_mode(*px4_modes.OFFBOARD, each=stream)
    r.run(2.0, each=stream)                   # yaw to north, settle
    z0, zs = r.pos()[2], []
    r.run(3.0, each=lambda: (stream(), zs.append(r.pos()[2])))
    out["att_hover_dz"] = max(abs(z - z0) for z in zs)
    tilt = math.radians(5.0)
    for name, q in (("pitch", q_ned(0, -tilt, 0)), ("roll", q_ned(tilt, 0, 0))):
        sp["q"], sp["thrust"] = q, hover / math.cos(tilt)
        v0 = r.vel()
        r.run(2.0, each=stream)
        x, y, z, w = r.quat_xyzw()
        out[f"att_{name}_tilt_deg"] = math.degrees(math.acos(min(1.0, 1 - 2 * (x * x + y * y))))
        out[f"att_{name}_dv"] = r.vel() - v0
        sp["q"], sp["thrust"] = q_ned(0, 0, 0), hover
        r.run(2.0, each=stream)
    rej = r.ep.stats.setpoints_rejected
    for bad in ([math.nan, 0, 0, 0], [0, 0, 0, 0]):
        r.tx.set_attitude_target_send(0, 1, 1, 0b111, bad, 0, 0, 0, hover)
    r.tx.set_attitude_target_send(0, 1, 1, 0b111, q_ned(0, 0, 0), 0, 0, 0, 1.5)     # thrust > 1
    r.tx.set_attitude_target_send(0, 1, 1, 0b1000_0011, q_ned(0, 0, 0), 0, 0, 0, hover)  # nothing enabled
    r.run(0.1)
    out["att_rejected"] = r.ep.stats.setpoints_rejected - rej
    out["att_reasons"] = dict(r.ep.stats.rejected_reasons)
    sp["mask"], sp["rates"] = 0b1000_0000, (0.0, 0.0, 0.5)      # body rates: yaw 0.5 rad/s clockwise
    yaws = []
    r.run(3.0, each=lambda: (stream(), yaws.append((r.t, r.yaw_enu()))))
    y = np.array(yaws[50:])
    out["att_yaw_rate_enu"] = float((np.unwrap(y[:, 1])[-1] - y[0, 1]) / (y[-1, 0] - y[0, 0]))
    # --- global position offboard ----------------------------------------------------------------
    pos_mask = POSITION_ONLY
    t3 = r.pos() + np.array([4.0, 0.0, 0.0])
    t3[2] = ALT_M
    lat, lon, _ = r.geo(t3)
    gsp = {"lat": int(lat * 1e7), "frame": M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}

    def stream_global():
        r.tx.set_position_target_global_int_send(0, 1, 1, gsp["frame"], pos_mask, gsp["lat"], int(lon * 1e7),
                                                 ALT_M, 0, 0, 0, 0, 0, 0, 0, 0)
    r.run(6.0, each=stream_global)
    out["global_err_m"] = float(np.linalg.norm(r.pos() - t3))
    out["global_mode"] = int(r.bank.mode[0])
    rej = r.ep.stats.setpoints_rejected
    gsp["lat"] = int(91 * 1e7)
    r.run(0.1, each=stream_global)
    gsp["lat"], gsp["frame"] = int(lat * 1e7), M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
    r.run(0.1, each=stream_global)
    out["global_rejected"] = r.ep.stats.setpoints_rejected - rej
    out["global_reasons"] = dict(r.ep.stats.rejected_reasons)
    r.run(0.5)
    out["global_after_bad_err_m"] = float(np.linalg.norm(r.pos() - t3))
    # --- POSCTL / ALTCTL: need manual control input (MANUAL_CONTROL), as PX4 -------------------
    out["posctl_no_rc"] = r.set_mode(px4_modes.MAIN_POSCTL)
    out["altctl_no_rc"] = r.set_mode(px4_modes.MAIN_ALTCTL)
    out["mode_after_no_rc"] = int(r.bank.mode[0])
    sticks = {"x": 0, "z": 500}

    def joystick():
        r.tx.manual_control_send(1, sticks["x"], 0, sticks["z"], 0, 0)
    r.run(0.3, each=joystick)
    out["posctl"] = r.set_mode(px4_modes.MAIN_POSCTL, each=joystick)
    r.run(1.0, each=joystick)
    p4 = r.pos()
    r.run(3.0, each=joystick)
    out["posctl_hold_m"] = float(np.linalg.norm(r.pos() - p4))
    yaw = r.yaw_enu()
    sticks["x"] = 300                                   # 30 % forward: 3 m/s (MPC_VEL_MANUAL 10)
    r.run(3.0, each=joystick)
    v = r.vel()
    out["posctl_fwd_speed"] = float(v[0] * math.cos(yaw) + v[1] * math.sin(yaw))
    out["posctl_side_speed"] = float(-v[0] * math.sin(yaw) + v[1] * math.cos(yaw))
    sticks["x"] = 0
    r.run(5.0, each=joystick)
    out["posctl_stopped_speed"] = float(np.linalg.norm(r.vel()))
    out["altctl"] = r.set_mode(px4_modes.MAIN_ALTCTL, each=joystick)
    z5 = r.pos()[2]
    r.run(3.0, each=joystick)
    out["altctl_dz"] = abs(float(r.pos()[2] - z5))
    out["altctl_mode"] = int(r.bank.mode[0])
    out["altctl_hb"] = px4_modes.split_custom_mode(r.heartbeat.custom_mode)
    r.run(1.0)                                          # the joystick goes silent: NAV_RCL_ACT 2
    out["rc_loss_mode"] = int(r.bank.mode[0])
    out["rc_loss_failsafe"] = bool(r.bank.failsafe[0])
    return out


def test_reposition_refusals_follow_px4(flight):
    assert flight["rep_no_flag"] == M.MAV_RESULT_UNSUPPORTED        # PX4 1.14: only CHANGE_MODE is known
    assert flight["rep_bad_lat"] == M.MAV_RESULT_DENIED
    assert flight["rep_bad_frame"] == M.MAV_RESULT_DENIED
    assert flight["rep_long_bad_lon"] == M.MAV_RESULT_DENIED
    assert flight["moved_after_refusals_m"] < 0.2


def test_goto_reaches_the_target_at_cruise_speed(flight):
    assert flight["rep1"] == M.MAV_RESULT_ACCEPTED and flight["rep1_mode"] == FlightMode.LOITER
    assert flight["rep1_err_m"] < 0.5
    assert abs(flight["rep1_speed"] - CRUISE_DEFAULT) < 0.15 * CRUISE_DEFAULT, flight["rep1_peak"]


def test_change_speed_changes_the_measured_speed(flight):
    assert flight["speed_ack"] == M.MAV_RESULT_ACCEPTED and flight["speed_reset_ack"] == M.MAV_RESULT_ACCEPTED
    assert flight["rep2"] == M.MAV_RESULT_ACCEPTED
    assert flight["rep2_err_m"] < 0.5
    assert abs(flight["rep2_speed"] - 2.0) < 0.3, flight["rep2_peak"]


def test_orbit_radius_direction_and_heading(flight):
    assert flight["orbit"] == M.MAV_RESULT_ACCEPTED
    assert flight["orbit_mode"] == FlightMode.ORBIT
    assert flight["orbit_hb"] == (px4_modes.MAIN_POSCTL, px4_modes.SUB_POSCTL_ORBIT)
    a = flight["orbit_log"]
    late = a[a[:, 0] > a[-1, 0] - 8.0]                  # after the approach
    radius = np.hypot(late[:, 1], late[:, 2])
    assert abs(radius.mean() - ORBIT_R) < 0.1 * ORBIT_R and radius.min() > 0.8 * ORBIT_R
    ang = np.unwrap(np.arctan2(late[:, 2], late[:, 1]))
    omega = (ang[-1] - ang[0]) / (late[-1, 0] - late[0, 0])
    assert omega < 0 and abs(-omega - ORBIT_V / ORBIT_R) < 0.15 * ORBIT_V / ORBIT_R     # clockwise
    face = np.arctan2(-late[:, 2], -late[:, 1])
    assert np.degrees(np.abs(np.angle(np.exp(1j * (late[:, 4] - face))))).max() < 10.0
    assert np.abs(late[:, 3]).max() < 0.3                 # altitude held (centre taken at the vehicle's)


def test_orbit_speed_out_of_range_stops_the_vehicle(flight):
    assert flight["orbit_fast"] == M.MAV_RESULT_ACCEPTED         # PX4: the task refuses it, not the ack
    assert flight["orbit_fast_speed"] < 0.3
    assert flight["hold"] == M.MAV_RESULT_ACCEPTED


def test_attitude_offboard_hovers_tilts_and_accelerates(flight):
    assert flight["att_offboard"] == M.MAV_RESULT_ACCEPTED
    assert flight["att_hover_dz"] < 0.5                 # hover thrust holds altitude (3 s, open loop)
    g = 9.81 * math.tan(math.radians(5.0)) * 2.0        # 2 s at a 5 deg tilt
    for name, axis in (("pitch", 1), ("roll", 0)):     # nose down -> north (ENU y), right -> east (x)
        dv = flight[f"att_{name}_dv"]
        assert 4.0 < flight[f"att_{name}_tilt_deg"] < 6.5, name
        assert 0.6 * g < dv[axis] < 1.2 * g and abs(dv[1 - axis]) < 0.25 * g, (name, dv)
    assert abs(flight["att_yaw_rate_enu"] + 0.5) < 0.1   # NED +0.5 rad/s (clockwise) = ENU -0.5


def test_attitude_target_bad_input_refused(flight):
    assert flight["att_rejected"] == 4
    r = flight["att_reasons"]
    assert r.get("bad quaternion", 0) == 2
    assert r.get("thrust 1.5 outside", 0) == 1
    assert r.get("type_mask enables neither attitude nor body rates", 0) == 1


def test_global_int_setpoints_fly_and_refuse(flight):
    assert flight["global_mode"] == FlightMode.OFFBOARD
    assert flight["global_err_m"] < 0.5
    assert flight["global_rejected"] >= 2
    assert any(k.startswith("coordinates out of range") for k in flight["global_reasons"])
    assert any(k.startswith("unsupported frame") for k in flight["global_reasons"])
    assert flight["global_after_bad_err_m"] < 0.5


def test_posctl_altctl_need_manual_control_and_hold(flight):
    assert flight["posctl_no_rc"] == M.MAV_RESULT_TEMPORARILY_REJECTED      # PX4 1.14: mode cannot run
    assert flight["altctl_no_rc"] == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert flight["mode_after_no_rc"] == FlightMode.OFFBOARD
    assert flight["posctl"] == M.MAV_RESULT_ACCEPTED
    assert flight["posctl_hold_m"] < 0.3                  # centred sticks hold the position
    assert abs(flight["posctl_fwd_speed"] - 3.0) < 0.45 and abs(flight["posctl_side_speed"]) < 0.3
    assert flight["posctl_stopped_speed"] < 0.3
    assert flight["altctl"] == M.MAV_RESULT_ACCEPTED and flight["altctl_mode"] == FlightMode.ALTCTL
    assert flight["altctl_hb"] == (px4_modes.MAIN_ALTCTL, 0)
    assert flight["altctl_dz"] < 0.3
    assert flight["rc_loss_mode"] == FlightMode.LAND and flight["rc_loss_failsafe"]   # RTL -> land here
