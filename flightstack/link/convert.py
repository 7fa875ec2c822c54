"""Decoding shared by both link implementations (frame changes go through `protocol.frames`)."""
from __future__ import annotations

import math

import numpy as np

from protocol.constants import STANDARD_GRAVITY_M_S2
from protocol.frames import ENU_NED, apply_axes

def normalised_quat(q_wxyz) -> np.ndarray:
    """Unit quaternion; ValueError for NaN or zero-length input (a malformed message)."""
    return np.array(unit_quat(*q_wxyz))


def unit_quat(w, x, y, z) -> list:
    """`normalised_quat` of four numbers as a list of floats (the same floats)."""
    w, x, y, z = float(w), float(x), float(y), float(z)
    n = math.sqrt(w * w + x * x + y * y + z * z)      # plain floats: np.linalg.norm costs ~5 us
    if not math.isfinite(n) or n < 1e-6:
        raise ValueError("degenerate quaternion %r" % ((w, x, y, z),))
    return [w / n, x / n, y / n, z / n]


def imu_acceleration_enu(q_ned_frd_wxyz, specific_force_frd_m_s2) -> np.ndarray:
    """Kinematic acceleration in ENU from an accelerometer's specific force (FRD body) and the
    attitude of that body in NED: rotate to NED, add gravity (NED +z is down), convert to ENU."""
    # Rotation matrix of the unit quaternion, in plain floats: scipy's Rotation (~60 us to build)
    # and np.cross (~30 us) dominated the link's poll at 500 robots x 50 Hz; this is ~3 us.
    w, x, y, z = (float(c) for c in q_ned_frd_wxyz)
    fx, fy, fz = (float(c) for c in specific_force_frd_m_s2)
    f_ned = ([
        (1 - 2 * (y * y + z * z)) * fx + 2 * (x * y - w * z) * fy + 2 * (x * z + w * y) * fz,
        2 * (x * y + w * z) * fx + (1 - 2 * (x * x + z * z)) * fy + 2 * (y * z - w * x) * fz,
        2 * (x * z - w * y) * fx + 2 * (y * z + w * x) * fy + (1 - 2 * (x * x + y * y)) * fz + STANDARD_GRAVITY_M_S2,
    ])
    return np.array(apply_axes(ENU_NED, f_ned))
