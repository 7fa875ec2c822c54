"""PX4 multicopter rate control (RateControl.cpp) for N vehicles: body-rate PID -> normalised
torque demand in [-1, 1] per axis (FLU: roll, pitch, yaw).

P on the rate error, I with per-axis limit (MC_RR_INT_LIM, ...), frozen in the direction of a
saturated actuator (the mixer's saturation flags of the previous tick) and reduced for big
errors (PX4's i_factor), D on the measured rate (not the error), so setpoint steps do not
kick. Integrators are reset and the torque is zero while idle (landed or disarmed), as PX4
does. One compiled step (`rate_control`), every autopilot tick.
"""
from __future__ import annotations

import numpy as np

from sim.autopilot.jit import njit
from sim.autopilot.params import ParamTable

I_FACTOR_RATE_RAD_S = float(np.radians(400.0))   # the I gain fades out for errors near this


class RateControl:
    """State: `integral` (N, 3), `rate_prev` (N, 3) the previous gyro sample (D term). Output:
    `torque_sp` (N, 3)."""

    def __init__(self, n: int, dt_s: float, params: ParamTable):
        self.n, self.dt_s, self.p = n, dt_s, params
        self.integral = np.zeros((n, 3))
        self.rate_prev = np.zeros((n, 3))
        self.torque_sp = np.zeros((n, 3))
        self._gains_version, self._gains = -1, None

    def reset(self, mask: np.ndarray) -> None:
        self.integral[mask] = 0.0

    def current_gains(self) -> tuple[np.ndarray, ...]:
        """(N, 3) P, I, D (no D on yaw) and integrator limits, rebuilt when a parameter changes."""
        p = self.p
        if self._gains_version != p.version:
            kd = p.stack("MC_ROLLRATE_D", "MC_PITCHRATE_D", "MC_ROLLRATE_D") * np.array([1.0, 1.0, 0.0])
            self._gains = tuple(np.ascontiguousarray(a, dtype=float) for a in (
                p.stack("MC_ROLLRATE_P", "MC_PITCHRATE_P", "MC_YAWRATE_P"),
                p.stack("MC_ROLLRATE_I", "MC_PITCHRATE_I", "MC_YAWRATE_I"), kd,
                p.stack("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM")))
            self._gains_version = p.version
        return self._gains

    def update(self, rate: np.ndarray, rate_sp: np.ndarray, idle: np.ndarray, sat_pos: np.ndarray,
               sat_neg: np.ndarray) -> np.ndarray:
        """rate, rate_sp (N, 3) FLU rad/s; idle (N,) bool; sat_pos / sat_neg (N, 3) bool: the
        mixer could not deliver more / less torque on that axis. Returns torque_sp (N, 3)."""
        kp, ki, kd, ilim = self.current_gains()
        out = np.empty((self.n, 3))
        rate_control(rate, rate_sp, idle, kp, ki, kd, ilim, self.dt_s, sat_pos, sat_neg, self.integral,
                     self.rate_prev, out)
        self.torque_sp = out
        return out


@njit(cache=True)
def rate_control(rate, rate_sp, idle, kp, ki, kd, ilim, dt, sat_pos, sat_neg, integral, rate_prev, torque_out):
    """PID per axis; integral and rate_prev updated in place."""
    for i in range(rate.shape[0]):
        for k in range(3):
            err = rate_sp[i, k] - rate[i, k]
            rd = (rate[i, k] - rate_prev[i, k]) / dt
            rate_prev[i, k] = rate[i, k]
            tq = kp[i, k] * err + integral[i, k] - kd[i, k] * rd
            e = 0.0 if (sat_pos[i, k] and err > 0) or (sat_neg[i, k] and err < 0) else err
            r = err / I_FACTOR_RATE_RAD_S
            i_factor = max(0.0, 1.0 - r * r)
            integ = min(max(integral[i, k] + i_factor * ki[i, k] * e * dt, -ilim[i, k]), ilim[i, k])
            integral[i, k] = 0.0 if idle[i] else integ
            torque_out[i, k] = 0.0 if idle[i] else min(max(tq, -1.0), 1.0)
