"""numba for the autopilot's compiled steps: `njit` (the identity without numba, so the package
still imports and runs, slowly, as plain Python loops) and the quaternion helpers that several
modules' kernels compile in (quaternions as (w, x, y, z) tuples of floats).

`cache=True` writes compiled code next to the module (or numba's user cache when that is
read-only), so spawned workers load it. A module whose kernels call these helpers calls
`protocol.jit_cache.refresh_if_stale(__file__, jit.__file__)` at import (numba keys its cache
on the kernel's own file only).
"""
from __future__ import annotations

import math

try:
    from numba import njit
except ImportError:                      # pragma: no cover - numba is a declared dependency
    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


@njit(cache=True)
def qmul(aw, ax, ay, az, bw, bx, by, bz):
    """Hamilton product a * b."""
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@njit(cache=True)
def qunit_pos(w, x, y, z):
    """Normalised quaternion on the w >= 0 hemisphere (the autopilot's canonical form)."""
    nq = math.sqrt(w * w + x * x + y * y + z * z)
    if nq > 0:
        w, x, y, z = w / nq, x / nq, y / nq, z / nq
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return w, x, y, z


@njit(cache=True)
def qbody_z(w, x, y, z):
    """Body z axis of the attitude in world axes."""
    return 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
