"""PX4 multicopter attitude control (AttitudeControl.cpp), vectorised: quaternion attitude
error -> body-rate setpoint, with reduced-attitude (tilt) priority over yaw.

The desired attitude is first split into the shortest rotation that aligns the thrust axis
(tilt) and the remaining rotation about it (yaw); yaw is scaled by MC_YAW_WEIGHT so that a big
yaw error never costs tilt tracking. The error quaternion times the P gains (MC_ROLL_P,
MC_PITCH_P, MC_YAW_P / MC_YAW_WEIGHT) gives body rates, plus a yaw-rate feed-forward, clamped
to MC_*RATE_MAX.
"""
from __future__ import annotations

import numpy as np

from sim.autopilot import quat
from sim.autopilot.params import ParamTable


class AttitudeControl:
    def __init__(self, n: int, params: ParamTable):
        self.n, self.p = n, params
        self.rate_sp = np.zeros((n, 3))
        self._up = np.tile([0.0, 0.0, 1.0], (n, 1))
        self._zeros = np.zeros(n)
        self._cache_version, self._cache = -1, None

    def update(self, q: np.ndarray, q_sp: np.ndarray, yaw_rate_ff: np.ndarray,
               body_z: np.ndarray | None = None) -> np.ndarray:
        """q, q_sp (N, 4) wxyz FLU body in ENU; yaw_rate_ff (N,) rad/s about world up;
        body_z: quat.body_z(q) if the caller already has it. Returns the body-rate setpoint (N, 3) FLU, rad/s."""
        p = self.p
        if self._cache_version != p.version:      # gains change only with a parameter set
            yaw_w = quat.clip(p["MC_YAW_WEIGHT"], 0.0, 1.0)
            gains = np.stack([p["MC_ROLL_P"], p["MC_PITCH_P"],
                              np.where(yaw_w > 1e-4, p["MC_YAW_P"] / np.maximum(yaw_w, 1e-4), 0.0)], axis=1)
            lim = np.radians(p.stack("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX"))
            self._cache, self._cache_version = (yaw_w, gains, lim), p.version
        yaw_w, gains, lim = self._cache
        e_z = quat.body_z(q) if body_z is None else body_z
        e_z_d = quat.body_z(q_sp)
        qd_red = quat.from_two_vectors(e_z, e_z_d)
        flip = (np.abs(qd_red[:, 1]) > 1 - 1e-5) | (np.abs(qd_red[:, 2]) > 1 - 1e-5)
        qd_red = np.where(flip[:, None], q_sp, quat.mul(qd_red, q))
        q_mix = quat.canonical(quat.mul(quat.conj(qd_red), q_sp))
        w0 = quat.clip(q_mix[:, 0], -1.0, 1.0)
        w3 = quat.clip(q_mix[:, 3], -1.0, 1.0)
        yaw_part = np.stack([np.cos(yaw_w * np.arccos(w0)), self._zeros, self._zeros,
                             np.sin(yaw_w * np.arcsin(w3))], axis=1)
        qd = quat.mul(qd_red, yaw_part)
        qe = quat.canonical(quat.mul(quat.conj(q), qd))
        rate = 2.0 * qe[:, 1:] * gains
        # Yaw-rate feed-forward about world up, expressed in body axes.
        up_body = quat.rotate_inv(q, self._up)
        rate += up_body * quat.zero_nan(yaw_rate_ff)[:, None]
        self.rate_sp = quat.clip(rate, -lim, lim)
        return self.rate_sp
