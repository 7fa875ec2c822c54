"""SET_POSITION_TARGET_LOCAL_NED -> autopilot OffboardSetpoint (ENU), with PX4's type_mask rules.

type_mask bits (POSITION_TARGET_TYPEMASK): 1/2/4 ignore x/y/z, 8/16/32 ignore vx/vy/vz,
64/128/256 ignore ax/ay/az, 512 force (unsupported, as in PX4 multicopter offboard),
1024 ignore yaw, 2048 ignore yaw rate. Ignored components become NaN ("not set"), which is what
the autopilot's position controller expects. Common masks: 3576 position only, 3527 velocity
only, 3135 acceleration only, 2048 position+velocity+acceleration+yaw, 3520 pos+vel.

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

from flightstack.link.convert import apply_axes, axis_map
from mission import frames
from sim.autopilot.api import OffboardSetpoint

MAX_POS_M = 1e5
MAX_VEL_M_S = 100.0
MAX_ACC_M_S2 = 100.0
MAX_YAW_RAD = 100.0
MAX_YAW_RATE_RAD_S = 100.0

IGNORE_POS = 0b111
IGNORE_VEL = 0b111 << 3
IGNORE_ACC = 0b111 << 6
FORCE_SET = 512
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048


def _norm_ok(v: list[float], lim: float) -> bool:
    """Finite and |v| <= lim over the set (non-NaN) components."""
    sq = 0.0
    for c in v:
        if c != c:
            continue
        if c in (math.inf, -math.inf):
            return False
        sq += c * c
    return sq <= lim * lim


ENU_NED = axis_map(frames.ned_to_enu)      # mission.frames' NED -> ENU as a signed axis map

_BODY_FRAMES = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_FRD)


def decode_local_ned(msg, heading_ned_rad: float = math.nan) -> tuple[Optional[OffboardSetpoint], str]:
    """(setpoint, "") or (None, reason) for a SET_POSITION_TARGET_LOCAL_NED message.
    `heading_ned_rad` (the vehicle's current NED yaw) is needed for the body frames."""
    frame = msg.coordinate_frame
    if frame != mavlink.MAV_FRAME_LOCAL_NED and frame not in _BODY_FRAMES:
        return None, f"unsupported frame {frame}"
    mask = int(msg.type_mask)
    if frame in _BODY_FRAMES and (mask & IGNORE_POS != IGNORE_POS or heading_ned_rad != heading_ned_rad):
        return None, "body-frame setpoints carry velocity/acceleration only"
    if mask & FORCE_SET:
        return None, "force setpoints unsupported"
    if mask & (IGNORE_POS | IGNORE_VEL | IGNORE_ACC) == IGNORE_POS | IGNORE_VEL | IGNORE_ACC:
        return None, "type_mask enables no position, velocity or acceleration"
    raw = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz)
    lin = [math.nan if (mask >> k) & 1 else float(raw[k]) for k in range(9)]
    if all(c != c for k, c in enumerate(lin) if not (mask >> k) & 1):
        return None, "every enabled field is NaN"
    for name, v, lim in (("position", lin[0:3], MAX_POS_M), ("velocity", lin[3:6], MAX_VEL_M_S),
                         ("acceleration", lin[6:9], MAX_ACC_M_S2)):
        if not _norm_ok(v, lim):
            return None, f"absurd {name} {v}"
    yaw = float(msg.yaw) if not mask & IGNORE_YAW else math.nan
    yaw_rate = float(msg.yaw_rate) if not mask & IGNORE_YAW_RATE else math.nan
    for name, v, lim in (("yaw", yaw, MAX_YAW_RAD), ("yaw rate", yaw_rate, MAX_YAW_RATE_RAD_S)):
        if v == v and not abs(v) <= lim:
            return None, f"absurd {name} {v}"
    if frame in _BODY_FRAMES:          # forward/right/down -> north/east/down by the current heading
        c, s_ = math.cos(heading_ned_rad), math.sin(heading_ned_rad)
        for k in (3, 6):
            f, r = lin[k], lin[k + 1]
            lin[k], lin[k + 1] = c * f - s_ * r, s_ * f + c * r
    enu = [apply_axes(ENU_NED, lin[0:3]), apply_axes(ENU_NED, lin[3:6]), apply_axes(ENU_NED, lin[6:9])]
    sp = OffboardSetpoint(
        position_m=tuple(enu[0]), velocity_m_s=tuple(enu[1]), acceleration_m_s2=tuple(enu[2]),
        yaw_rad=frames.yaw_ned_to_enu(yaw) if yaw == yaw else math.nan,
        # NED yaw rate turns about down, ENU about up: same physical rotation, opposite sign
        yaw_rate_rad_s=-yaw_rate if yaw_rate == yaw_rate else math.nan,
    )
    return sp, ""
