"""PX4 multicopter attitude control (AttitudeControl.cpp) for N vehicles: quaternion attitude
error -> body-rate setpoint, with reduced-attitude (tilt) priority over yaw.

The desired attitude is first split into the shortest rotation that aligns the thrust axis
(tilt) and the remaining rotation about it (yaw); yaw is scaled by MC_YAW_WEIGHT so that a big
yaw error never costs tilt tracking. The error quaternion times the P gains (MC_ROLL_P,
MC_PITCH_P, MC_YAW_P / MC_YAW_WEIGHT) gives body rates, plus a yaw-rate feed-forward, clamped
to MC_*RATE_MAX. One compiled step (`attitude_control`), every autopilot tick.
"""
from __future__ import annotations

import math

import numpy as np

from protocol.jit_cache import refresh_if_stale
from sim.autopilot import jit
from sim.autopilot.jit import njit, qbody_z, qmul
from sim.autopilot.params import ParamTable

refresh_if_stale(__file__, jit.__file__)


class AttitudeControl:
    """Output: `rate_sp` (N, 3) FLU rad/s of the last update."""

    def __init__(self, n: int, params: ParamTable):
        self.n, self.p = n, params
        self.rate_sp = np.zeros((n, 3))
        self._gains_version, self._gains = -1, None

    def current_gains(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) P gains (yaw divided by the weight), (N,) yaw weight, (N, 3) rate limits [rad/s],
        rebuilt only when a parameter changes."""
        p = self.p
        if self._gains_version != p.version:
            yaw_w = np.minimum(np.maximum(p["MC_YAW_WEIGHT"], 0.0), 1.0)
            gains = np.stack([p["MC_ROLL_P"], p["MC_PITCH_P"],
                              np.where(yaw_w > 1e-4, p["MC_YAW_P"] / np.maximum(yaw_w, 1e-4), 0.0)], axis=1)
            lim = np.radians(p.stack("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX"))
            self._gains = tuple(np.ascontiguousarray(a, dtype=float) for a in (gains, yaw_w, lim))
            self._gains_version = p.version
        return self._gains

    def update(self, q: np.ndarray, body_z: np.ndarray, q_sp: np.ndarray, yaw_rate_ff: np.ndarray) -> np.ndarray:
        """q, q_sp (N, 4) wxyz FLU body in ENU; body_z (N, 3) body z axis of q (the estimator's);
        yaw_rate_ff (N,) rad/s about world up (NaN: none). Returns the body-rate setpoint (N, 3)."""
        gains, yaw_w, lim = self.current_gains()
        out = np.empty((self.n, 3))
        attitude_control(q, body_z, q_sp, yaw_rate_ff, gains, yaw_w, lim, out)
        self.rate_sp = out
        return out


@njit(cache=True)
def attitude_control(q, bz, q_sp, yaw_rate_ff, gains, yaw_w, lim, rate_out):
    """Tilt first (shortest rotation of the thrust axis), yaw scaled by MC_YAW_WEIGHT, yaw-rate
    feed-forward about world up in body axes, clamped to the rate limits."""
    for i in range(q.shape[0]):
        qw, qx, qy, qz = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        sw, sx, sy, sz = q_sp[i, 0], q_sp[i, 1], q_sp[i, 2], q_sp[i, 3]
        ax, ay, az = bz[i, 0], bz[i, 1], bz[i, 2]
        bx, by, bzz = qbody_z(sw, sx, sy, sz)
        # shortest rotation from the body z axis to the desired one (from_two_vectors)
        d = ax * bx + ay * by + az * bzz
        rw, rx, ry, rz = 1.0 + d, ay * bzz - az * by, az * bx - ax * bzz, ax * by - ay * bx
        if d < -1.0 + 1e-6:
            rw, rx, ry, rz = 0.0, 0.0, az, -ay            # a x (1, 0, 0)
            if math.sqrt(ry * ry + rz * rz) < 1e-6:
                rx, ry, rz = -az, 0.0, ax                 # a x (0, 1, 0)
        nr = math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
        if nr > 0:
            rw, rx, ry, rz = rw / nr, rx / nr, ry / nr, rz / nr
        if abs(rx) > 1 - 1e-5 or abs(ry) > 1 - 1e-5:
            rw, rx, ry, rz = sw, sx, sy, sz               # upside-down flip: full attitude
        else:
            rw, rx, ry, rz = qmul(rw, rx, ry, rz, qw, qx, qy, qz)
        mw, mx, my, mz = qmul(rw, -rx, -ry, -rz, sw, sx, sy, sz)
        if mw < 0:
            mw, mz = -mw, -mz
        w0 = min(max(mw, -1.0), 1.0)
        w3 = min(max(mz, -1.0), 1.0)
        yw = yaw_w[i]
        dw, dx, dy, dz = qmul(rw, rx, ry, rz, math.cos(yw * math.acos(w0)), 0.0, 0.0, math.sin(yw * math.asin(w3)))
        ew, ex, ey, ez = qmul(qw, -qx, -qy, -qz, dw, dx, dy, dz)
        if ew < 0:
            ex, ey, ez = -ex, -ey, -ez
        # world up in body axes: rotate (0, 0, 1) by conj(q)
        ux, uy, uz = -qx, -qy, -qz
        tx, ty = 2.0 * uy, -2.0 * ux                      # t = 2 u x (0, 0, 1)
        ff = yaw_rate_ff[i]
        if ff != ff:
            ff = 0.0
        up_x = qw * tx + (uy * 0.0 - uz * ty)
        up_y = qw * ty + (uz * tx - ux * 0.0)
        up_z = 1.0 + (ux * ty - uy * tx)
        r = (2.0 * ex * gains[i, 0] + up_x * ff, 2.0 * ey * gains[i, 1] + up_y * ff,
             2.0 * ez * gains[i, 2] + up_z * ff)
        for k in range(3):
            rate_out[i, k] = min(max(r[k], -lim[i, k]), lim[i, k])
