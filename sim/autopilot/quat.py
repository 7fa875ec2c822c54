"""Batched quaternion helpers, (w, x, y, z) order, arrays of shape (N, 4) (and vectors (N, 3)).

Used by the estimator and the attitude controller. Everything is row-wise numpy: no loops over
vehicles. Rotations map body (FLU) vectors to the world (ENU).
"""
from __future__ import annotations

import numpy as np

_add_reduce = np.add.reduce     # np.sum without its Python wrapper (same result)
_CONJ = np.array([1.0, -1.0, -1.0, -1.0])


def clip(x, lo, hi):
    """np.clip without its Python wrapper overhead (same values, NaN propagates)."""
    return np.minimum(np.maximum(x, lo), hi)


def zero_nan(x):
    """NaN -> 0 (cheaper than np.nan_to_num; inputs here are never infinite)."""
    x = np.asarray(x, dtype=float)
    return np.where(x == x, x, 0.0)


def rownorm(x: np.ndarray, keepdims: bool = False) -> np.ndarray:
    """Euclidean norm along the last axis (cheaper than np.linalg.norm for small batches)."""
    return np.sqrt(_add_reduce(x * x, axis=-1, keepdims=keepdims))


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """PyBullet order (x, y, z, w) -> (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    return q[..., [3, 0, 1, 2]]


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b, row-wise."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def conj(q: np.ndarray) -> np.ndarray:
    return q * _CONJ


def normalize(q: np.ndarray) -> np.ndarray:
    n = rownorm(q, keepdims=True)
    return q / np.where(n > 0, n, 1.0)


def canonical(q: np.ndarray) -> np.ndarray:
    """Same rotation with w >= 0."""
    return np.where(q[..., :1] < 0, -q, q)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (cheaper than np.cross for small batches)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = ay * bz - az * by
    out[..., 1] = az * bx - ax * bz
    out[..., 2] = ax * by - ay * bx
    return out


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate body vectors v (N, 3) into the world by q (N, 4)."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def rotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate world vectors v into the body frame of q."""
    return rotate(conj(q), v)


def body_z(q: np.ndarray) -> np.ndarray:
    """Third column of the rotation matrix: the body z axis (thrust axis) in the world."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def yaw(q: np.ndarray) -> np.ndarray:
    """ENU yaw (heading of body x from east, counter-clockwise), rad."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def from_rotation_matrix(r: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) quaternions (w >= 0), branch-free enough for batches."""
    m00, m11, m22 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    tr = m00 + m11 + m22
    q = np.empty((r.shape[0], 4))
    # Four candidate formulas, pick the numerically best per row.
    cand = np.stack([tr, m00, m11, m22], axis=1)
    k = np.argmax(cand, axis=1)
    s0 = np.sqrt(np.maximum(1.0 + tr, 1e-12)) * 2
    if not k.any():
        # Every row takes the trace formula (near-level attitudes: the usual case): build only it.
        q[:, 0] = 0.25 * s0
        q[:, 1] = (r[:, 2, 1] - r[:, 1, 2]) / s0
        q[:, 2] = (r[:, 0, 2] - r[:, 2, 0]) / s0
        q[:, 3] = (r[:, 1, 0] - r[:, 0, 1]) / s0
        return canonical(normalize(q))
    s1 = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-12)) * 2
    s2 = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 1e-12)) * 2
    s3 = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 1e-12)) * 2
    q0 = np.stack([0.25 * s0, (r[:, 2, 1] - r[:, 1, 2]) / s0, (r[:, 0, 2] - r[:, 2, 0]) / s0,
                   (r[:, 1, 0] - r[:, 0, 1]) / s0], axis=1)
    q1 = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s1, 0.25 * s1, (r[:, 0, 1] + r[:, 1, 0]) / s1,
                   (r[:, 0, 2] + r[:, 2, 0]) / s1], axis=1)
    q2 = np.stack([(r[:, 0, 2] - r[:, 2, 0]) / s2, (r[:, 0, 1] + r[:, 1, 0]) / s2, 0.25 * s2,
                   (r[:, 1, 2] + r[:, 2, 1]) / s2], axis=1)
    q3 = np.stack([(r[:, 1, 0] - r[:, 0, 1]) / s3, (r[:, 0, 2] + r[:, 2, 0]) / s3,
                   (r[:, 1, 2] + r[:, 2, 1]) / s3, 0.25 * s3], axis=1)
    q = np.choose(k[:, None], [q0, q1, q2, q3])
    return canonical(normalize(q))


def from_two_vectors(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest rotation taking unit vectors a to b (rows). Anti-parallel rows get a 180 deg
    rotation about an axis orthogonal to a."""
    d = _add_reduce(a * b, axis=-1)
    c = cross(a, b)
    q = np.concatenate([(1.0 + d)[:, None], c], axis=1)
    anti = d < -1.0 + 1e-6
    if np.any(anti):
        aa = a[anti]
        axis = np.cross(aa, np.array([1.0, 0.0, 0.0]))
        small = np.linalg.norm(axis, axis=1) < 1e-6
        axis[small] = np.cross(aa[small], np.array([0.0, 1.0, 0.0]))
        q[anti] = np.concatenate([np.zeros((aa.shape[0], 1)), axis], axis=1)
    return normalize(q)


def small_rotation(delta_rad: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) (small) -> quaternions."""
    ang = rownorm(delta_rad, keepdims=True)
    half = 0.5 * ang
    s = np.where(ang > 1e-12, np.sin(half) / np.where(ang > 1e-12, ang, 1.0), 0.5)
    return np.concatenate([np.cos(half), s * delta_rad], axis=-1)
