"""Offboard setpoints -> autopilot setpoints (ENU), with PX4's type_mask rules:
SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT -> OffboardSetpoint, SET_ATTITUDE_TARGET ->
OffboardAttitude (docs/MAVLINK.md). The rest of this docstring is about the local one.

type_mask bits: `protocol.offboard` (POSITION_TARGET_TYPEMASK). Ignored components become NaN
("not set"), which is what the autopilot's position controller expects; the force bit is refused,
as in PX4 multicopter offboard.

MAV_FRAME_BODY_NED and MAV_FRAME_BODY_FRD (MAVSDK's set_velocity_body) carry velocity and
acceleration in heading-aligned axes (forward, right, down), rotated by the current yaw, as PX4.
A setpoint is refused (the vehicle keeps its last good one, so it stays safe; the endpoint counts
it) when: the frame is another one, or a body frame with position; the force bit is set; nothing is enabled; every
enabled field is NaN; or an enabled field is infinite or absurd (|pos| > 1e5 m, |vel| > 100 m/s,
|acc| > 100 m/s^2, |yaw| > 100 rad, |yaw rate| > 100 rad/s). A NaN in *some* enabled fields means
"not set" for that component (PX4 semantics).
"""
from __future__ import annotations

import math
from typing import Optional

from pymavlink.dialects.v20 import common as mavlink

from protocol import frames
from protocol.frames import ENU_NED
from protocol.offboard import FORCE_SET, IGNORE_ACCELERATION, IGNORE_POSITION, IGNORE_VELOCITY, IGNORE_YAW, \
    IGNORE_YAW_RATE
from sim.autopilot.api import OffboardAttitude, OffboardSetpoint

MAX_POS_M = 1e5
MAX_VEL_M_S = 100.0
MAX_ACC_M_S2 = 100.0
MAX_YAW_RAD = 100.0
MAX_YAW_RATE_RAD_S = 100.0


def _sq_norm(a: float, b: float, c: float) -> float:
    """Sum of squares of the set (non-NaN) components: a group passes when this is <= limit^2,
    which also refuses an infinite component (its square makes the sum infinite)."""
    sq = 0.0
    if a == a:
        sq += a * a
    if b == b:
        sq += b * b
    if c == c:
        sq += c * c
    return sq


_BODY_FRAMES = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_FRD)


(_J0, _S0), (_J1, _S1), (_J2, _S2) = ENU_NED          # NED -> ENU (the map is its own inverse)
# type_mask bits 0..8 -> which of x..afz are ignored; (offset, name, limit) of the three groups
_IGNORED = [tuple(bool((bits >> k) & 1) for k in range(9)) for bits in range(512)]
_GROUPS = ((0, "position", MAX_POS_M), (3, "velocity", MAX_VEL_M_S), (6, "acceleration", MAX_ACC_M_S2))
# type_mask bits 0..8 -> (the groups with an enabled field, which groups are wholly ignored)
_PLAN = [(tuple(g for g in _GROUPS if (bits >> g[0]) & 7 != 7), tuple((bits >> k) & 7 == 7 for k in (0, 3, 6)))
         for bits in range(512)]


def _enu3(v: list, k: int) -> tuple:
    """`tuple(apply_axes(ENU_NED, v[k:k + 3]))` without the slice and the list."""
    return (v[k + _J0] if _S0 > 0 else -v[k + _J0], v[k + _J1] if _S1 > 0 else -v[k + _J1],
            v[k + _J2] if _S2 > 0 else -v[k + _J2])


_NAN_ENU3 = _enu3([math.nan] * 3, 0)      # what _enu3 makes of a wholly ignored group


def decode_local_ned(msg, heading_ned_rad: float = math.nan) -> tuple[Optional[OffboardSetpoint], str]:
    """(setpoint, "") or (None, reason) for a SET_POSITION_TARGET_LOCAL_NED message.
    `heading_ned_rad` (the vehicle's current NED yaw) is needed for the body frames."""
    return decode_local_ned_fields(msg.coordinate_frame, msg.type_mask,
                                   (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz),
                                   msg.yaw, msg.yaw_rate, heading_ned_rad)


def decode_local_ned_fields(frame: int, type_mask: int, raw: tuple, yaw_f: float, yaw_rate_f: float,
                            heading_ned_rad: float = math.nan) -> tuple[Optional[OffboardSetpoint], str]:
    """`decode_local_ned` of the message's fields: coordinate_frame, type_mask, the nine NED
    position/velocity/acceleration floats, yaw and yaw_rate (the endpoint's fast path passes
    them straight from the unpacked frame)."""
    body = frame != mavlink.MAV_FRAME_LOCAL_NED
    if body and frame not in _BODY_FRAMES:
        return None, f"unsupported frame {frame}"
    mask = int(type_mask)
    if body and (mask & IGNORE_POSITION != IGNORE_POSITION or heading_ned_rad != heading_ned_rad):
        return None, "body-frame setpoints carry velocity/acceleration only"
    if mask & FORCE_SET:
        return None, "force setpoints unsupported"
    lin_bits = mask & (IGNORE_POSITION | IGNORE_VELOCITY | IGNORE_ACCELERATION)
    if lin_bits == IGNORE_POSITION | IGNORE_VELOCITY | IGNORE_ACCELERATION:
        return None, "type_mask enables no position, velocity or acceleration"
    if lin_bits:
        lin = [math.nan if ignored else float(c) for ignored, c in zip(_IGNORED[lin_bits], raw)]
    else:
        lin = [float(c) for c in raw]
    for c in lin:                      # ignored fields are NaN: this looks at the enabled ones
        if c == c:
            break
    else:
        return None, "every enabled field is NaN"
    checked, ignored_groups = _PLAN[lin_bits]
    for k, name, lim in checked:       # a wholly ignored group is all NaN: its sum is 0, it passes
        if not _sq_norm(lin[k], lin[k + 1], lin[k + 2]) <= lim * lim:
            return None, f"absurd {name} {lin[k:k + 3]}"
    yaw = float(yaw_f) if not mask & IGNORE_YAW else math.nan
    yaw_rate = float(yaw_rate_f) if not mask & IGNORE_YAW_RATE else math.nan
    if yaw == yaw and not abs(yaw) <= MAX_YAW_RAD:
        return None, f"absurd yaw {yaw}"
    if yaw_rate == yaw_rate and not abs(yaw_rate) <= MAX_YAW_RATE_RAD_S:
        return None, f"absurd yaw rate {yaw_rate}"
    if body:                           # forward/right/down -> north/east/down by the current heading
        c, s_ = math.cos(heading_ned_rad), math.sin(heading_ned_rad)
        for k in (3, 6):
            f, r = lin[k], lin[k + 1]
            lin[k], lin[k + 1] = c * f - s_ * r, s_ * f + c * r
        pos, vel, acc = _enu3(lin, 0), _enu3(lin, 3), _enu3(lin, 6)
    else:
        pos = _NAN_ENU3 if ignored_groups[0] else _enu3(lin, 0)
        vel = _NAN_ENU3 if ignored_groups[1] else _enu3(lin, 3)
        acc = _NAN_ENU3 if ignored_groups[2] else _enu3(lin, 6)
    return OffboardSetpoint(
        pos, vel, acc,
        frames.yaw_ned_to_enu(yaw) if yaw == yaw else math.nan,
        # NED yaw rate turns about down, ENU about up: same physical rotation, opposite sign
        -yaw_rate if yaw_rate == yaw_rate else math.nan,
    ), ""


# --- SET_ATTITUDE_TARGET -----------------------------------------------------------------------
ATT_IGNORE_ROLL_RATE, ATT_IGNORE_PITCH_RATE, ATT_IGNORE_YAW_RATE = 1, 2, 4
ATT_THRUST_BODY_SET, ATT_IGNORE_THROTTLE, ATT_IGNORE_ATTITUDE = 32, 64, 128


def decode_attitude_target(type_mask: int, q_wxyz, thrust: float, rates_frd, thrust_body=None
                           ) -> tuple[Optional[OffboardAttitude], str]:
    """(setpoint, "") or (None, reason) for SET_ATTITUDE_TARGET's fields, as PX4's receiver reads
    them: attitude unless ATTITUDE_IGNORE (q FRD in NED, body yaw rate its feed-forward unless
    ignored); else body rates if roll and pitch rates are both enabled (an ignored yaw rate is
    zero); else nothing (refused). The thrust is `thrust` unless THROTTLE_IGNORE, or -thrust_body
    z with THRUST_BODY_SET; an ignored thrust is 0, as in PX4 (the setpoint struct starts zeroed).
    A non-finite or zero quaternion, non-finite enabled rates or a thrust outside [0, 1] are
    refused (older PX4 receivers dropped non-finite targets; this one keeps the last good one)."""
    mask = int(type_mask)
    attitude = not mask & ATT_IGNORE_ATTITUDE
    rates_on = not mask & (ATT_IGNORE_ROLL_RATE | ATT_IGNORE_PITCH_RATE)
    if not attitude and not rates_on:
        return None, "type_mask enables neither attitude nor body rates"
    thrust_v = 0.0
    if mask & ATT_THRUST_BODY_SET:
        if thrust_body is None or len(thrust_body) != 3:
            return None, "thrust_body set but this dialect carries no thrust_body field"
        thrust_v = -float(thrust_body[2])
    elif not mask & ATT_IGNORE_THROTTLE:
        thrust_v = float(thrust)
    if not 0.0 <= thrust_v <= 1.0:
        return None, f"thrust {thrust_v} outside [0, 1]"
    p, q_, r = (float(c) for c in rates_frd)
    yaw_rate_ned = math.nan if mask & ATT_IGNORE_YAW_RATE else r
    if attitude:
        qs = [float(c) for c in q_wxyz]
        norm = math.sqrt(sum(c * c for c in qs))
        if not (math.isfinite(norm) and norm > 1e-6):
            return None, f"bad quaternion {qs}"
        if yaw_rate_ned == yaw_rate_ned and not abs(yaw_rate_ned) <= MAX_YAW_RATE_RAD_S:
            return None, f"absurd yaw rate {yaw_rate_ned}"
        q_enu = frames.quat_ned_frd_to_enu_flu([c / norm for c in qs])
        return OffboardAttitude(quaternion_wxyz=tuple(float(c) for c in q_enu), thrust=thrust_v,
                                yaw_rate_rad_s=-yaw_rate_ned if yaw_rate_ned == yaw_rate_ned else math.nan), ""
    frd = (p, q_, 0.0 if yaw_rate_ned != yaw_rate_ned else yaw_rate_ned)
    if not all(math.isfinite(c) and abs(c) <= MAX_YAW_RATE_RAD_S for c in frd):
        return None, f"bad body rates {frd}"
    return OffboardAttitude(body_rates_rad_s=tuple(float(c) for c in frames.flu_to_frd(frd)), thrust=thrust_v), ""


# --- SET_POSITION_TARGET_GLOBAL_INT -------------------------------------------------------------
_GLOBAL_FRAMES = {mavlink.MAV_FRAME_GLOBAL_INT: "amsl", mavlink.MAV_FRAME_GLOBAL: "amsl",
                  mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: "rel", mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: "rel"}


def global_to_local_ned(lat_deg: float, lon_deg: float, alt_m: float, frame: int, home) -> tuple[Optional[list], str]:
    """NED metres from home of a global position (alt AMSL, or above home in the relative-alt
    frames), or (None, reason): unknown / terrain frame, latitude outside [-90, 90], longitude
    outside [-180, 180], a non-finite value."""
    kind = _GLOBAL_FRAMES.get(int(frame))
    if kind is None:
        return None, f"unsupported frame {frame}"
    if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(alt_m)):
        return None, "non-finite coordinates"
    if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
        return None, f"coordinates out of range (lat {lat_deg}, lon {lon_deg})"
    amsl = alt_m if kind == "amsl" else alt_m + home.alt_m
    enu = frames.geodetic_to_enu(lat_deg, lon_deg, amsl, home.lat_deg, home.lon_deg, home.alt_m)
    return list(frames.enu_to_ned(enu)), ""


def decode_global_int(msg, home, heading_ned_rad: float = math.nan) -> tuple[Optional[OffboardSetpoint], str]:
    """SET_POSITION_TARGET_GLOBAL_INT (lat/lon in 1e-7 deg) -> setpoint, with the local rules
    (`decode_local_ned_fields`); the position is converted only when the mask enables it."""
    mask = int(msg.type_mask)
    north = east = down = math.nan
    if int(msg.coordinate_frame) not in _GLOBAL_FRAMES:
        return None, f"unsupported frame {msg.coordinate_frame}"
    if mask & IGNORE_POSITION != IGNORE_POSITION:
        ned, reason = global_to_local_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7, float(msg.alt),
                                          msg.coordinate_frame, home)
        if ned is None:
            return None, reason
        north, east, down = ned
    return decode_local_ned_fields(mavlink.MAV_FRAME_LOCAL_NED, mask,
                                   (north, east, down, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz),
                                   msg.yaw, msg.yaw_rate, heading_ned_rad)
