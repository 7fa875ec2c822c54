"""PX4-style hover thrust estimator (mc_hover_thrust_estimator), one scalar Kalman filter per
vehicle, for N vehicles.

State: hover thrust h (normalised collective thrust that balances weight). Measurement: the
vertical kinematic acceleration a_z (ENU, up), modelled from the vertical component of the
thrust setpoint T_z as a_z = g * T_z / h - g. Process noise HTE_HT_NOISE (per sqrt(s)); the
measurement noise is tracked on-line from the innovations (PX4 does the same); innovations
beyond HTE_ACC_GATE standard deviations are rejected. It fuses only in the air and below
HTE_VXY_THR / HTE_VZ_THR, so a carried cable share (a steady extra downward force) is learned
as a higher hover thrust and the velocity integrator does not have to hold it. The thrust
used in the model is the setpoint passed through the motors' first-order lag (airframe
motor_time_constant_s), and fusion starts only once the smooth-takeoff ramp is over, so the
motor spin-up at takeoff is not mistaken for a heavier vehicle. One compiled step
(`hover_thrust_estimator`) at the navigation rate.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sim.autopilot.jit import njit
from sim.autopilot.params import ParamTable

G_M_S2 = 9.80665   # PX4 CONSTANTS_ONE_G
HOVER_MIN, HOVER_MAX = 0.1, 0.9
LP_TAU_S = 0.5     # time constant of the residual mean / variance low-pass


class HteParams(NamedTuple):
    """(N,) live parameter arrays, by their PX4 names in lower case."""
    hte_ht_noise: np.ndarray
    hte_acc_gate: np.ndarray
    hte_ht_err_init: np.ndarray
    hte_vxy_thr: np.ndarray
    hte_vz_thr: np.ndarray

    @classmethod
    def from_table(cls, p: ParamTable) -> "HteParams":
        return cls(*(p[f.upper()] for f in cls._fields))


class HoverThrustEstimator:
    """State: `hover_thrust` (N,), its variance `var`, the lagged thrust, the adapted
    measurement noise `acc_var` and residual mean; `innovation`, `test_ratio` of the last update."""

    def __init__(self, n: int, dt_s: float, params: ParamTable, initial: np.ndarray, motor_tau_s: float = 0.0):
        self.n, self.dt_s, self.p = n, dt_s, params
        # Produced thrust lags the setpoint by the motor time constant: the filter compares the
        # acceleration with a first-order-lagged thrust setpoint, not the raw one.
        self._lag_a = 1.0 - float(np.exp(-dt_s / motor_tau_s)) if motor_tau_s > 0 else 1.0
        self._params = HteParams.from_table(params)
        self.thrust_lagged = np.zeros(n)
        self.hover_thrust = np.minimum(np.maximum(np.asarray(initial, dtype=float).reshape(n), HOVER_MIN), HOVER_MAX)
        self.var = params["HTE_HT_ERR_INIT"] ** 2 * np.ones(n)
        self.acc_var = np.full(n, 5.0)          # (m/s^2)^2, adapted from the innovations
        self.innovation = np.zeros(n)
        self.test_ratio = np.zeros(n)
        self.resid_mean = np.zeros(n)

    def reset_variance(self, mask: np.ndarray) -> None:
        """Restart the uncertainty (e.g. at takeoff) without forgetting the estimate."""
        self.var = np.where(mask, self.p["HTE_HT_ERR_INIT"] ** 2, self.var)

    def update(self, in_air: np.ndarray, acc_z_m_s2: np.ndarray, thrust_z: np.ndarray, vel_m_s: np.ndarray) -> None:
        """in_air (N,) bool: may fuse (flying, past the takeoff ramp, no ground contact);
        acc_z (N,) up; thrust_z (N,) vertical component of the thrust setpoint (normalised, up
        positive); vel (N, 3) estimated velocity. `hover_thrust` becomes a fresh array."""
        h_new = np.empty(self.n)
        hover_thrust_estimator(in_air, acc_z_m_s2, thrust_z, vel_m_s, self._lag_a, self.dt_s, self._params,
                               self.hover_thrust, h_new, self.thrust_lagged, self.var, self.acc_var,
                               self.resid_mean, self.innovation, self.test_ratio)
        self.hover_thrust = h_new

    @property
    def valid(self) -> np.ndarray:
        """PX4 publishes the estimate as valid once its 1-sigma is below 0.1 (normalised)."""
        return np.sqrt(self.var) < 0.1


@njit(cache=True)
def hover_thrust_estimator(in_air, acc_z, thrust_z, vel, lag_a, dt, hp, h_old, h_out, lagged, var, acc_var,
                           resid_mean, innovation, test_ratio):
    """One Kalman step per vehicle (hp: `HteParams`); state arrays updated in place, the new
    estimate written to h_out. A persistent residual bias (a load hooked on, a cable share
    growing) raises the variance to the error that bias implies, so it is learned quickly;
    the residual mean and the variance about it are low-passed after the update (the bias is
    not counted as measurement noise)."""
    g = G_M_S2
    alpha = dt / (LP_TAU_S + dt)
    for i in range(acc_z.shape[0]):
        lagged[i] += lag_a * (thrust_z[i] - lagged[i])
        tz, h = lagged[i], h_old[i]
        slow = math.hypot(vel[i, 0], vel[i, 1]) < hp.hte_vxy_thr[i] and abs(vel[i, 2]) < hp.hte_vz_thr[i]
        active = in_air[i] and slow and tz > 0.0
        v = var[i] + (hp.hte_ht_noise[i] ** 2) * dt
        jac = -g * tz / (h * h)
        implied = (resid_mean[i] / (jac if abs(jac) > 1e-6 else -1e-6)) ** 2
        if active:
            v = max(v, min(implied, hp.hte_ht_err_init[i] ** 2))
        innov = acc_z[i] - (g * tz / h - g)
        s = jac * v * jac + acc_var[i]
        ratio = innov * innov / (hp.hte_acc_gate[i] ** 2 * s)
        ok = active and ratio < 1.0
        k = v * jac / s
        if ok:
            h = min(max(h + k * innov, HOVER_MIN), HOVER_MAX)
            v = max((1.0 - k * jac) * v, 1e-10)
        h_out[i] = h
        if active:
            var[i] = v
            resid = acc_z[i] - (g * tz / h - g)
            mean = (1 - alpha) * resid_mean[i] + alpha * resid
            acc_var[i] = min(max((1 - alpha) * acc_var[i] + alpha * (resid - mean) ** 2, 0.5), 100.0)
            resid_mean[i], innovation[i], test_ratio[i] = mean, innov, ratio
        else:
            resid_mean[i], innovation[i], test_ratio[i] = 0.0, 0.0, 0.0
