"""PX4-style hover thrust estimator (mc_hover_thrust_estimator), one scalar Kalman filter per
vehicle, all vehicles at once.

State: hover thrust h (normalised collective thrust that balances weight). Measurement: the
vertical kinematic acceleration a_z (ENU, up), modelled from the vertical component of the
thrust setpoint T_z as a_z = g * T_z / h - g. Process noise HTE_HT_NOISE (per sqrt(s)); the
measurement noise is tracked on-line from the innovations (PX4 does the same); innovations
beyond HTE_ACC_GATE standard deviations are rejected. It fuses only in the air and below
HTE_VXY_THR / HTE_VZ_THR, so a carried cable share (a steady extra downward force) is learned
as a higher hover thrust and the velocity integrator does not have to hold it. The thrust
used in the model is the setpoint passed through the motors' first-order lag (airframe
motor_time_constant_s), and fusion starts only once the smooth-takeoff ramp is over, so the
motor spin-up at takeoff is not mistaken for a heavier vehicle.
"""
from __future__ import annotations

import numpy as np

from sim.autopilot import quat

from sim.autopilot.params import ParamTable

G_M_S2 = 9.80665   # PX4 CONSTANTS_ONE_G
HOVER_MIN, HOVER_MAX = 0.1, 0.9


class HoverThrustEstimator:
    def __init__(self, n: int, dt_s: float, params: ParamTable, initial: np.ndarray, motor_tau_s: float = 0.0):
        self.n, self.dt_s, self.p = n, dt_s, params
        # Produced thrust lags the setpoint by the motor time constant: the filter compares the
        # acceleration with a first-order-lagged thrust setpoint, not the raw one.
        self._lag_a = 1.0 - float(np.exp(-dt_s / motor_tau_s)) if motor_tau_s > 0 else 1.0
        self.thrust_lagged = np.zeros(n)
        self.hover_thrust = quat.clip(np.asarray(initial, dtype=float).reshape(n), HOVER_MIN, HOVER_MAX)
        self.var = params["HTE_HT_ERR_INIT"] ** 2 * np.ones(n)
        self.acc_var = np.full(n, 5.0)          # (m/s^2)^2, adapted from the innovations
        self.innovation = np.zeros(n)
        self.test_ratio = np.zeros(n)
        self.resid_mean = np.zeros(n)
        self._lp_tau_s = 0.5                   # innovation-variance low-pass time constant

    def reset_variance(self, mask: np.ndarray) -> None:
        """Restart the uncertainty (e.g. at takeoff) without forgetting the estimate."""
        self.var = np.where(mask, self.p["HTE_HT_ERR_INIT"] ** 2, self.var)

    def update(self, in_air: np.ndarray, acc_z_m_s2: np.ndarray, thrust_z: np.ndarray,
               vel_m_s: np.ndarray) -> None:
        """in_air (N,) bool; acc_z (N,) up; thrust_z (N,) vertical component of the thrust
        setpoint (normalised, up positive); vel (N, 3) estimated velocity."""
        p, dt = self.p, self.dt_s
        self.thrust_lagged += self._lag_a * (thrust_z - self.thrust_lagged)
        thrust_z = self.thrust_lagged
        h = self.hover_thrust
        slow = (np.hypot(vel_m_s[:, 0], vel_m_s[:, 1]) < p["HTE_VXY_THR"]) & (np.abs(vel_m_s[:, 2]) < p["HTE_VZ_THR"])
        active = in_air & slow & (thrust_z > 0.0)
        # Predict; a persistent residual bias (a load hooked on, a cable share growing) means
        # the hover thrust changed: the variance is raised to the error that bias implies.
        var = self.var + (p["HTE_HT_NOISE"] ** 2) * dt
        jac = -G_M_S2 * thrust_z / (h * h)
        implied = (self.resid_mean / np.where(np.abs(jac) > 1e-6, jac, -1e-6)) ** 2
        var = np.where(active, np.maximum(var, np.minimum(implied, p["HTE_HT_ERR_INIT"] ** 2)), var)
        # Measurement model
        pred = G_M_S2 * thrust_z / h - G_M_S2
        innov = acc_z_m_s2 - pred
        s = jac * var * jac + self.acc_var
        ratio = innov * innov / (p["HTE_ACC_GATE"] ** 2 * s)
        ok = active & (ratio < 1.0)
        k = var * jac / s
        h_new = quat.clip(h + k * innov, HOVER_MIN, HOVER_MAX)
        var_new = np.maximum((1.0 - k * jac) * var, 1e-10)
        self.hover_thrust = np.where(ok, h_new, h)
        self.var = np.where(active, np.where(ok, var_new, var), self.var)
        # Residual statistics after the update: mean (bias detector) and variance about the
        # mean (measurement noise), both low-passed; the bias is not counted as noise.
        resid = acc_z_m_s2 - (G_M_S2 * thrust_z / self.hover_thrust - G_M_S2)
        alpha = dt / (self._lp_tau_s + dt)
        mean = (1 - alpha) * self.resid_mean + alpha * resid
        acc_var = quat.clip((1 - alpha) * self.acc_var + alpha * (resid - mean) ** 2, 0.5, 100.0)
        self.resid_mean = np.where(active, mean, 0.0)
        self.acc_var = np.where(active, acc_var, self.acc_var)
        self.innovation = np.where(active, innov, 0.0)
        self.test_ratio = np.where(active, ratio, 0.0)

    @property
    def valid(self) -> np.ndarray:
        """PX4 publishes the estimate as valid once its 1-sigma is below 0.1 (normalised)."""
        return np.sqrt(self.var) < 0.1
