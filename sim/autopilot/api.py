"""Types shared by the autopilot, the MAVLink endpoint and the world (the contract between them).

All vectors here are in the world's ENU frame (x east, y north, z up) and FLU body axes;
the MAVLink endpoint converts to NED/FRD at its boundary via `protocol.frames`.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from protocol import px4_modes
from protocol.mav_enums import MavLandedState, MavResult

NAN3 = (float("nan"),) * 3


class FlightMode(enum.IntEnum):
    """Autopilot flight modes (the subset of PX4's nav states this vehicle implements)."""
    MANUAL = 0      # disarmed / idle on the ground
    POSCTL = 1      # position hold on sticks-centred (used as the "hold" on manual request)
    TAKEOFF = 2     # AUTO.TAKEOFF
    LOITER = 3      # AUTO.LOITER (hold position) - also the failsafe target
    LAND = 4        # AUTO.LAND
    OFFBOARD = 5    # OFFBOARD
    MISSION = 6     # AUTO.MISSION (sim/autopilot/navigator.py flies the uploaded mission)
    RTL = 7         # AUTO.RTL (navigator: climb, return, descend, land)
    ORBIT = 8       # PX4's orbit flight task (MAV_CMD_DO_ORBIT), reported as POSCTL sub-mode ORBIT
    ALTCTL = 9      # altitude control: needs manual control input (MANUAL_CONTROL), as PX4


# HEARTBEAT.custom_mode of each mode (protocol.px4_modes: the one PX4 encoding, both sides).
PX4_CUSTOM_MODE = {
    FlightMode.MANUAL: px4_modes.custom_mode(px4_modes.MAIN_MANUAL),
    FlightMode.POSCTL: px4_modes.custom_mode(*px4_modes.POSCTL),
    FlightMode.TAKEOFF: px4_modes.custom_mode(px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_TAKEOFF),
    FlightMode.LOITER: px4_modes.custom_mode(*px4_modes.HOLD),
    FlightMode.LAND: px4_modes.custom_mode(px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_LAND),
    FlightMode.OFFBOARD: px4_modes.custom_mode(*px4_modes.OFFBOARD),
    FlightMode.MISSION: px4_modes.custom_mode(px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_MISSION),
    FlightMode.RTL: px4_modes.custom_mode(px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_RTL),
    FlightMode.ORBIT: px4_modes.custom_mode(px4_modes.MAIN_POSCTL, px4_modes.SUB_POSCTL_ORBIT),
    FlightMode.ALTCTL: px4_modes.custom_mode(px4_modes.MAIN_ALTCTL),
}


# The autopilot answers commands with MAV_RESULT and reports MAV_LANDED_STATE: the MAVLink enums
# themselves (protocol.mav_enums), under the names this package has always used.
LandedState = MavLandedState
CommandResult = MavResult


@dataclass
class OffboardSetpoint:
    """An offboard setpoint in ENU. NaN components are 'not set' (PX4 semantics): the position
    controller feeds forward whatever velocity/acceleration is set and closes the loop on what
    position/velocity is set. yaw_rad is ENU yaw (NaN: keep heading)."""
    position_m: tuple[float, float, float] = NAN3
    velocity_m_s: tuple[float, float, float] = NAN3
    acceleration_m_s2: tuple[float, float, float] = NAN3
    yaw_rad: float = float("nan")
    yaw_rate_rad_s: float = float("nan")


@dataclass
class OffboardAttitude:
    """SET_ATTITUDE_TARGET in ENU/FLU (PX4 offboard attitude or body-rate control). With
    `quaternion_wxyz` set (FLU body in ENU) it is an attitude setpoint, `yaw_rate_rad_s` (about
    up) its feed-forward; without it, `body_rates_rad_s` (FLU, NaN component: zero) is a rate
    setpoint. `thrust` is the normalised collective [0, 1] (PX4: an ignored throttle is 0)."""
    quaternion_wxyz: tuple[float, float, float, float] | None = None
    body_rates_rad_s: tuple[float, float, float] = NAN3
    thrust: float = 0.0
    yaw_rate_rad_s: float = float("nan")


@dataclass
class VehicleEstimate:
    """What the autopilot believes about itself (noisy GNSS/RTK-like estimate, not ground truth)."""
    t_s: float
    position_m: np.ndarray          # ENU, relative to home
    velocity_m_s: np.ndarray        # ENU
    acceleration_m_s2: np.ndarray   # ENU, specific force minus gravity (IMU-derived)
    quaternion_wxyz: np.ndarray     # FLU body in ENU
    body_rates_rad_s: np.ndarray    # FLU
    armed: bool
    mode: FlightMode
    landed_state: LandedState
    thrust_setpoint: float = 0.0    # collective, normalised [0, 1]
    hover_thrust: float = 0.5       # hover-thrust estimate, normalised
    battery_remaining: float = 1.0  # 0..1
    failsafe: bool = False
    extras: dict = field(default_factory=dict)


class SwarmEstimates(NamedTuple):
    """`AutopilotBank.estimates()`: the vectors of every vehicle's `VehicleEstimate` as (N, ...)
    arrays (row i = vehicle i), same frames and units."""
    t_s: float
    position_m: np.ndarray          # (N, 3)
    velocity_m_s: np.ndarray        # (N, 3)
    acceleration_m_s2: np.ndarray   # (N, 3)
    quaternion_wxyz: np.ndarray     # (N, 4)
    body_rates_rad_s: np.ndarray    # (N, 3)
