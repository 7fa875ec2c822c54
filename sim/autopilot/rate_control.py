"""PX4 multicopter rate control (RateControl.cpp), vectorised: body-rate PID -> normalised
torque demand in [-1, 1] per axis (FLU: roll, pitch, yaw).

P on the rate error, I with per-axis limit (MC_RR_INT_LIM, ...) and frozen in the direction of
a saturated actuator (the mixer's saturation flags), D on the measured rate (not the error), so
setpoint steps do not kick. Integrators are reset while landed (PX4 does the same).
"""
from __future__ import annotations

import numpy as np

from sim.autopilot import quat

from sim.autopilot.params import ParamTable

_I_FACTOR_RATE_RAD_S = float(np.radians(400.0))


class RateControl:
    def __init__(self, n: int, dt_s: float, params: ParamTable):
        self.n, self.dt_s, self.p = n, dt_s, params
        self.integral = np.zeros((n, 3))
        self._rate_prev = np.zeros((n, 3))
        self.torque_sp = np.zeros((n, 3))
        # Saturation flags from the mixer: positive / negative direction saturated (N, 3).
        self.sat_pos = np.zeros((n, 3), dtype=bool)
        self.sat_neg = np.zeros((n, 3), dtype=bool)
        self._cache_version, self._cache = -1, None

    def reset(self, mask: np.ndarray) -> None:
        self.integral[mask] = 0.0

    def update(self, rate: np.ndarray, rate_sp: np.ndarray, landed: np.ndarray) -> np.ndarray:
        p, dt = self.p, self.dt_s
        if self._cache_version != p.version:      # gains change only with a parameter set
            self._cache = (p.stack("MC_ROLLRATE_P", "MC_PITCHRATE_P", "MC_YAWRATE_P"),
                           p.stack("MC_ROLLRATE_I", "MC_PITCHRATE_I", "MC_YAWRATE_I"),
                           p.stack("MC_ROLLRATE_D", "MC_PITCHRATE_D", "MC_ROLLRATE_D") * np.array([1.0, 1.0, 0.0]),
                           p.stack("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM"))
            self._cache_version = p.version
        kp, ki, kd, lim = self._cache
        err = rate_sp - rate
        rate_d = (rate - self._rate_prev) / dt
        self._rate_prev = rate.copy()
        torque = kp * err + self.integral - kd * rate_d
        # Integrate unless that would push further into saturation.
        e = np.where((self.sat_pos & (err > 0)) | (self.sat_neg & (err < 0)), 0.0, err)
        # PX4 reduces the I gain for big errors (i_factor), to limit windup during flips.
        i_factor = np.maximum(0.0, 1.0 - (err / _I_FACTOR_RATE_RAD_S) ** 2)
        integ = quat.clip(self.integral + i_factor * ki * e * dt, -lim, lim)
        self.integral = np.where(landed[:, None], 0.0, integ)
        self.torque_sp = quat.clip(torque, -1.0, 1.0)
        return self.torque_sp
