"""Frame conventions, in one place.

- The simulator world and every mission file use the local ENU frame: x east, y north, z up,
  metres, origin at the mission's home point on the ground.
- MAVLink uses NED (x north, y east, z down) for positions and FRD (forward, right, down) for
  body axes. Conversions between the two happen only at the MAVLink boundary, through the
  functions below (the vehicle endpoint in `sim/mavlink` and the links in `flightstack/link`).
- Geodetic positions (GLOBAL_POSITION_INT, GPS_RAW_INT, HOME_POSITION) use a local tangent
  plane around home (WGS-84 radii); errors are far below GNSS noise over a few kilometres.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def enu_to_ned(v):
    """ENU vector(s) (..., 3) -> NED. The map is its own inverse."""
    a = np.asarray(v, dtype=float)
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


ned_to_enu = enu_to_ned


def _quat_mul(a, b):
    """Hamilton product of quaternions in (w, x, y, z) order (last axis; (..., 4) arrays)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def _quat_mul_f(a, b) -> list:
    """`_quat_mul` of two 4-sequences of floats, in plain Python floats: the same operations in
    the same order (so the same IEEE results, signed zeros included) without numpy's per-call
    cost on a single quaternion."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]


# Rotation ENU->NED as a quaternion (w, x, y, z): 180 deg about the axis (1, 1, 0)/sqrt(2).
_Q_NED_ENU = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
# Rotation FLU body -> FRD body: 180 deg about x.
_Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])
_Q_ENU_NED = _Q_NED_ENU * np.array([1.0, -1.0, -1.0, -1.0])     # conjugate
_F_NED_ENU, _F_FLU_FRD, _F_ENU_NED = (q.tolist() for q in (_Q_NED_ENU, _Q_FLU_FRD, _Q_ENU_NED))


def _positive_w(q):
    """q, or -q where its w < 0 (or NaN: same as the scalar test `q[0] >= 0`)."""
    if q.ndim == 1:
        return q if q[0] >= 0 else -q
    return np.where(q[..., :1] >= 0, q, -q)


def _convert(q_wxyz, left: list, left_a: np.ndarray) -> np.ndarray:
    if type(q_wxyz) is list or type(q_wxyz) is tuple or (type(q_wxyz) is np.ndarray and q_wxyz.shape == (4,)):
        w, x, y, z = (float(c) for c in q_wxyz)
        q = _quat_mul_f(_quat_mul_f(left, (w, x, y, z)), _F_FLU_FRD)
        return np.array(q if q[0] >= 0 else [-c for c in q])
    return _positive_w(_quat_mul(_quat_mul(left_a, np.asarray(q_wxyz, dtype=float)), _Q_FLU_FRD))


def quat_enu_flu_to_ned_frd_floats(w: float, x: float, y: float, z: float) -> list:
    """`quat_enu_flu_to_ned_frd` of one quaternion given as four floats, as a list of floats."""
    q = _quat_mul_f(_quat_mul_f(_F_NED_ENU, (w, x, y, z)), _F_FLU_FRD)
    return q if q[0] >= 0 else [-c for c in q]


def quat_ned_frd_to_enu_flu_floats(w: float, x: float, y: float, z: float) -> list:
    """`quat_ned_frd_to_enu_flu` of one quaternion given as four floats, as a list of floats."""
    q = _quat_mul_f(_quat_mul_f(_F_ENU_NED, (w, x, y, z)), _F_FLU_FRD)
    return q if q[0] >= 0 else [-c for c in q]


def quat_enu_flu_to_ned_frd_factors() -> tuple[list, list]:
    """(left, right): `quat_enu_flu_to_ned_frd(q)` is left * q * right, then the w >= 0 sign
    (for callers that compute it in a compiled loop)."""
    return list(_F_NED_ENU), list(_F_FLU_FRD)


def quat_enu_flu_to_ned_frd(q_wxyz):
    """Attitude of an FLU body in ENU (w, x, y, z) -> attitude of the FRD body in NED (w, x, y, z).
    Also (..., 4) arrays (one row per attitude)."""
    return _convert(q_wxyz, _F_NED_ENU, _Q_NED_ENU)


def quat_ned_frd_to_enu_flu(q_wxyz):
    """Inverse of `quat_enu_flu_to_ned_frd`."""
    return _convert(q_wxyz, _F_ENU_NED, _Q_ENU_NED)


def flu_to_frd(v):
    """Body vector(s) FLU -> FRD (also FRD -> FLU)."""
    a = np.asarray(v, dtype=float)
    return np.stack([a[..., 0], -a[..., 1], -a[..., 2]], axis=-1)


frd_to_flu = flu_to_frd


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """Heading: ENU yaw (from east, counter-clockwise) -> NED yaw (from north, clockwise)."""
    return math.atan2(math.cos(yaw_enu_rad), math.sin(yaw_enu_rad))


yaw_ned_to_enu = yaw_enu_to_ned


def enu_to_geodetic(enu_m, lat0_deg: float, lon0_deg: float, alt0_m: float):
    """Local ENU (metres from home) -> (lat_deg, lon_deg, alt_m AMSL)."""
    e, n, u = (float(x) for x in enu_m)
    return enu_to_geodetic_scalars(e, n, u, float(lat0_deg), float(lon0_deg), float(alt0_m))


@njit(cache=True)
def enu_to_geodetic_scalars(e, n, u, lat0_deg, lon0_deg, alt0_m):
    """`enu_to_geodetic` on plain floats, compiled (the vehicle's batched telemetry calls it)."""
    lat0 = math.radians(lat0_deg)
    s = math.sin(lat0)
    r_n = _WGS84_A_M / math.sqrt(1 - _WGS84_E2 * s * s)  # prime vertical radius
    r_m = r_n * (1 - _WGS84_E2) / (1 - _WGS84_E2 * s * s)  # meridian radius
    lat = lat0_deg + math.degrees(n / r_m)
    lon = lon0_deg + math.degrees(e / (r_n * math.cos(lat0)))
    return lat, lon, alt0_m + u


def geodetic_to_enu(lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float, lon0_deg: float, alt0_m: float):
    """Inverse of `enu_to_geodetic`: returns np.array([e, n, u]) in metres."""
    lat0 = math.radians(lat0_deg)
    s = math.sin(lat0)
    r_n = _WGS84_A_M / math.sqrt(1 - _WGS84_E2 * s * s)
    r_m = r_n * (1 - _WGS84_E2) / (1 - _WGS84_E2 * s * s)
    n = math.radians(lat_deg - lat0_deg) * r_m
    e = math.radians(lon_deg - lon0_deg) * r_n * math.cos(lat0)
    return np.array([e, n, alt_m - alt0_m])


def axis_map(convert) -> tuple:
    """The signed axis permutation that `convert` (a vector conversion of this module such as
    `enu_to_ned`) applies, read off the unit vectors once: ((source index, sign), ...) per output
    axis. `apply_axes` then converts plain floats bit-identically to `convert` without numpy's
    per-call cost on 3-vectors, while this module stays the one definition of the frames."""
    m = np.asarray(convert(np.eye(3)), dtype=float)      # row j: the image of unit vector j
    out = []
    for k in range(3):
        nz = np.flatnonzero(m[:, k])
        if len(nz) != 1 or abs(m[nz[0], k]) != 1.0:
            raise ValueError(f"{convert.__name__} is not a signed axis permutation")
        out.append((int(nz[0]), float(m[nz[0], k])))
    return tuple(out)


def apply_axes(amap: tuple, v) -> list:
    """`v` (3 floats) converted by `amap` (from `axis_map`)."""
    return [v[j] if s > 0 else -v[j] for j, s in amap]     # negation, like numpy's (NaN sign too)


ENU_NED = axis_map(enu_to_ned)         # ENU <-> NED (the map is its own inverse)
FLU_FRD = axis_map(flu_to_frd)         # FLU <-> FRD body axes (likewise)
