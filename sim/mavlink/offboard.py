"""SET_POSITION_TARGET_LOCAL_NED -> autopilot OffboardSetpoint (ENU), with PX4's type_mask rules.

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
from sim.autopilot.api import OffboardSetpoint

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
