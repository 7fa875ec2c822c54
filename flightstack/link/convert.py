"""Decoding shared by both link implementations (frame changes go through `mission.frames`)."""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from mission import frames

GRAVITY_M_S2 = 9.80665

# MAV_LANDED_STATE -> LinkTelemetry.landed
LANDED_NAMES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}


def normalised_quat(q_wxyz) -> np.ndarray:
    """Unit quaternion; ValueError for NaN or zero-length input (a malformed message)."""
    q = np.asarray(q_wxyz, dtype=float)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-6:
        raise ValueError("degenerate quaternion %r" % (q_wxyz,))
    return q / n


def imu_acceleration_enu(q_ned_frd_wxyz, specific_force_frd_m_s2) -> np.ndarray:
    """Kinematic acceleration in ENU from an accelerometer's specific force (FRD body) and the
    attitude of that body in NED: rotate to NED, add gravity (NED +z is down), convert to ENU."""
    w, x, y, z = q_ned_frd_wxyz
    f_ned = Rotation.from_quat([x, y, z, w]).apply(np.asarray(specific_force_frd_m_s2, dtype=float))
    return frames.ned_to_enu(f_ned + np.array([0.0, 0.0, GRAVITY_M_S2]))
