"""PX4-style hover thrust estimator (mc_hover_thrust_estimator), one scalar Kalman filter per
vehicle, for N vehicles.

State: hover thrust h (normalised collective thrust that balances weight). Measurement: the
vertical kinematic acceleration a_z (ENU, up), modelled from the vertical component of the
thrust setpoint T_z as a_z = g * T_z / h - g. PX4's ZeroOrderHoverThrustEkf: the state is a
random walk whose variance grows by HTE_HT_NOISE^2 dt^2 per step (dt the navigation period);
the measurement noise is learned from the residual about its low-passed mean plus H P H;
innovations beyond HTE_ACC_GATE standard deviations are rejected, and when the rejections are
one-sided (a sudden change) the state variance is bumped. So a change of load is learned
slowly (time constant ~8 s at the noise floor, as PX4 in the same world: docs/PX4.md "Model
against firmware"); the velocity integrator takes it up first. It fuses only in the air and
below HTE_VXY_THR / HTE_VZ_THR. The thrust used in the model is the setpoint passed through
the motors' first-order lag (airframe motor_time_constant_s), and fusion starts only once the
smooth-takeoff ramp is over, so the motor spin-up at takeoff is not mistaken for a heavier
vehicle. One compiled step (`hover_thrust_estimator`) at the navigation rate.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sim.autopilot.jit import njit
from sim.autopilot.params import ParamTable

G_M_S2 = 9.80665   # PX4 CONSTANTS_ONE_G
HOVER_MIN, HOVER_MAX = 0.1, 0.9
LPF_TAU_S = 1.0    # PX4 _lpf_time_constant: residual mean and signed test ratio low-pass
NOISE_TAU_S = 2.0  # PX4 _noise_learning_time_constant: measurement noise learning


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
        self.ratio_lpf = np.zeros(n)            # low-passed signed innovation test ratio

    def reset_variance(self, mask: np.ndarray) -> None:
        """Restart the uncertainty (e.g. at takeoff) without forgetting the estimate."""
        reset_var(np.ascontiguousarray(mask, dtype=bool), self.p["HTE_HT_ERR_INIT"], self.var)

    def update(self, in_air: np.ndarray, acc_z_m_s2: np.ndarray, thrust_z: np.ndarray, vel_m_s: np.ndarray) -> None:
        """in_air (N,) bool: may fuse (flying, past the takeoff ramp, no ground contact);
        acc_z (N,) up; thrust_z (N,) vertical component of the thrust setpoint (normalised, up
        positive); vel (N, 3) estimated velocity. `hover_thrust` becomes a fresh array."""
        h_new = np.empty(self.n)
        hover_thrust_estimator(in_air, acc_z_m_s2, thrust_z, vel_m_s, self._lag_a, self.dt_s, self._params,
                               self.hover_thrust, h_new, self.thrust_lagged, self.var, self.acc_var,
                               self.resid_mean, self.innovation, self.test_ratio, self.ratio_lpf)
        self.hover_thrust = h_new

    @property
    def valid(self) -> np.ndarray:
        """PX4's validity test: state variance below 0.001 (1-sigma ~0.03, normalised)."""
        return self.var < 0.001


@njit(cache=True)
def reset_var(mask, err_init, var):
    """reset_variance in place: var = HTE_HT_ERR_INIT^2 where mask."""
    for i in range(var.shape[0]):
        if mask[i]:
            var[i] = err_init[i] ** 2


@njit(cache=True)
def hover_thrust_estimator(in_air, acc_z, thrust_z, vel, lag_a, dt, hp, h_old, h_out, lagged, var, acc_var,
                           resid_mean, innovation, test_ratio, ratio_lpf):
    """One ZeroOrderHoverThrustEkf step per vehicle (hp: `HteParams`), as PX4: predict
    P += HTE_HT_NOISE^2 dt^2; fuse a_z when the test ratio passes, else bump P (1e3 Q dt) if
    the low-passed signed test ratio says the rejections are one-sided (a sudden change of
    hover thrust); low-pass the residual (LPF_TAU_S) and the signed test ratio; learn the
    measurement noise from the residual about its mean plus H P H (NOISE_TAU_S), in [1, 400].
    State arrays updated in place, the new estimate written to h_out."""
    g = G_M_S2
    alpha = dt / (LPF_TAU_S + dt)
    alpha_n = dt / (NOISE_TAU_S + dt)
    for i in range(acc_z.shape[0]):
        if not (math.isfinite(acc_z[i]) and math.isfinite(thrust_z[i])):   # PX4 skips such samples
            h_out[i] = h_old[i]
            innovation[i], test_ratio[i] = 0.0, 0.0
            continue
        lagged[i] += lag_a * (thrust_z[i] - lagged[i])
        tz, h = lagged[i], h_old[i]
        slow = math.hypot(vel[i, 0], vel[i, 1]) < hp.hte_vxy_thr[i] and abs(vel[i, 2]) < hp.hte_vz_thr[i]
        active = in_air[i] and slow and tz > 0.0
        if not active:
            h_out[i] = h
            innovation[i], test_ratio[i] = 0.0, 0.0
            continue
        q = hp.hte_ht_noise[i] ** 2
        v = var[i] + q * dt * dt
        jac = -g * tz / (h * h)
        r = acc_var[i]
        s = max(jac * v * jac + r, r)
        innov = acc_z[i] - (g * tz / h - g)
        k = v * jac / s
        ratio = innov * innov / (hp.hte_acc_gate[i] ** 2 * s)
        resid = innov
        if ratio < 1.0:
            h = min(max(h + k * innov, HOVER_MIN), HOVER_MAX)
            v = min(max((1.0 - k * jac) * v, 1e-10), 1.0)
            resid = acc_z[i] - (g * tz / h - g)
        elif abs(ratio_lpf[i]) > 0.2:
            v = v + 1e3 * q * dt
        signed = min(max(ratio if innov >= 0 else -ratio, -1.0), 1.0)
        resid_mean[i] = (1 - alpha) * resid_mean[i] + alpha * resid
        ratio_lpf[i] = (1 - alpha) * ratio_lpf[i] + alpha * signed
        nb = resid - resid_mean[i]
        acc_var[i] = min(max((1 - alpha_n) * acc_var[i] + alpha_n * (nb * nb + jac * v * jac), 1.0), 400.0)
        var[i] = v
        h_out[i] = h
        innovation[i], test_ratio[i] = innov, ratio
