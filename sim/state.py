"""Ground-truth snapshot of the world (simulator side only: sensors, autopilot estimators,
MAVLink telemetry sources and the flight recorder read it; the flight stack never does)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass
class WorldState:
    t_s: float
    robot_pos_m: np.ndarray        # (N, 3) ENU, centre of mass
    robot_vel_m_s: np.ndarray      # (N, 3) ENU
    robot_quat_xyzw: np.ndarray    # (N, 4) FLU body in ENU, PyBullet order
    robot_omega_rad_s: np.ndarray  # (N, 3) body rates, FLU body axes
    robot_accel_m_s2: np.ndarray   # (N, 3) ENU, kinematic acceleration (finite difference of velocity)
    hook_pos_m: np.ndarray         # (N, 3) ENU, cable attachment points under the robots
    payload_pos_m: np.ndarray      # (3,) ENU
    payload_vel_m_s: np.ndarray    # (3,)
    payload_quat_xyzw: np.ndarray  # (4,)
    tension_n: np.ndarray          # (N,) >= 0, 0 when slack or released
    attached: np.ndarray           # (N,) bool, cable hooked to payload
    wind_m_s: np.ndarray           # (N, 3) wind at each robot
    rotor_speed_rad_s: np.ndarray  # (N, 4)
    # (N,) bool: some rotor of the robot commanded at full speed (mixer output clipped at 1),
    # i.e. its thrust is at the hard cap. Filled by World.state() (the report's view); None in
    # the autopilot's per-tick buffer, which does not need it.
    thrust_saturated: Optional[np.ndarray] = None
