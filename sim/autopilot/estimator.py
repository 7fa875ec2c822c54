"""GNSS/RTK-like state estimate from ground truth, for all vehicles at once.

The vehicle flies on this estimate, never on truth. Error model per axis (seeded numpy
Generator, drawn in a fixed order so lockstep runs repeat bit for bit):
- position: first-order Gauss-Markov error (sigma = gnss_noise_m, correlation time
  `pos_tau_s`, like an RTK/EKF solution wandering slowly) plus small white noise;
- velocity: white noise; attitude: small random rotation; body rates: gyro white noise;
- acceleration: kinematic acceleration from truth (IMU specific force minus gravity) plus noise.
Set `imu_noise=False` for noise-free attitude/rate/acceleration in unit tests.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.jit_cache import refresh_if_stale
from sim.autopilot import jit
from sim.autopilot.jit import njit, qbody_z, qmul, qunit_pos
from sim.state import WorldState

refresh_if_stale(__file__, jit.__file__)


@dataclass(frozen=True)
class EstimatorNoise:
    pos_gm_sigma_m: float = 0.02
    pos_tau_s: float = 5.0
    pos_white_m: float = 0.004
    vel_white_m_s: float = 0.02
    att_white_rad: float = 0.002
    gyro_white_rad_s: float = 0.005
    acc_white_m_s2: float = 0.1

    @classmethod
    def from_gnss(cls, gnss_noise_m: float, imu_noise: bool = True) -> "EstimatorNoise":
        g = float(gnss_noise_m)
        k = 1.0 if imu_noise else 0.0
        return cls(pos_gm_sigma_m=g, pos_white_m=0.2 * g, vel_white_m_s=g,
                   att_white_rad=0.002 * k, gyro_white_rad_s=0.005 * k, acc_white_m_s2=0.1 * k)


class StateEstimator:
    """Batched estimate arrays: pos_m, vel_m_s, acc_m_s2 (ENU), quat_wxyz, rates_rad_s (FLU), yaw_rad.

    Two parts with their own rates, as in PX4: `update_nav` (position, velocity, acceleration:
    EKF2's vehicle_local_position, every `nav_dt_s`) and `update_att` (attitude and gyro, every
    autopilot tick; compiled)."""

    def __init__(self, n: int, dt_s: float, rng: np.random.Generator, noise: EstimatorNoise,
                 nav_dt_s: float | None = None):
        self.n, self.dt_s, self.rng, self.noise = n, dt_s, rng, noise
        self.nav_dt_s = float(dt_s if nav_dt_s is None else nav_dt_s)
        self._phi = float(np.exp(-self.nav_dt_s / noise.pos_tau_s))
        self._gm_drive = np.sqrt(1.0 - self._phi ** 2) * noise.pos_gm_sigma_m   # Gauss-Markov driving noise
        self._pos_err = rng.standard_normal((n, 3)) * noise.pos_gm_sigma_m
        self.pos_m = np.zeros((n, 3))
        self.vel_m_s = np.zeros((n, 3))
        self.acc_m_s2 = np.zeros((n, 3))
        self.quat_wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.rates_rad_s = np.zeros((n, 3))
        self.yaw_rad = np.zeros(n)
        self.body_z = np.tile([0.0, 0.0, 1.0], (n, 1))
        self.initialised = False
        # injected GNSS fault per vehicle (MAVLink FAILURE_TYPE: 0 OK, 1 OFF, 2 STUCK, 4 WRONG)
        self.gnss_fault = np.zeros(n, dtype=np.int64)

    def set_gnss_fault(self, i: int, failure_type: int) -> None:
        """MAV_CMD_INJECT_FAILURE on the GNSS (sim.autopilot.failure_injection). OFF and WRONG
        (PX4's EKF gates the 1 deg / 100 m jump out): the estimate dead-reckons on the
        accelerometer; STUCK: the receiver repeats its last fix, the estimate holds it; OK: the
        next update is GNSS-aided again (an EKF reset to the receiver)."""
        self.gnss_fault[i] = int(failure_type)

    def update_nav(self, truth: WorldState) -> None:
        """Position (Gauss-Markov + white), velocity and acceleration estimate: one draw (N, 12)."""
        nz, r, n = self.noise, self.rng.standard_normal((self.n, 12)), self.n
        pos_prev, vel_prev = self.pos_m, self.vel_m_s
        pos, vel, acc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        nav_estimate(truth.robot_pos_m, truth.robot_vel_m_s, truth.robot_accel_m_s2, r, self._phi, self._gm_drive,
                     nz.pos_white_m, nz.vel_white_m_s, nz.acc_white_m_s2, self._pos_err, pos, vel, acc)
        self.pos_m, self.vel_m_s, self.acc_m_s2 = pos, vel, acc
        if self.initialised and self.gnss_fault.any():
            self._unaided(pos_prev, vel_prev)
        self.initialised = True

    def _unaided(self, pos_prev: np.ndarray, vel_prev: np.ndarray) -> None:
        """Vehicles with a GNSS fault: STUCK holds the last position and velocity; OFF/WRONG
        integrate the accelerometer estimate from the last estimate (dead reckoning)."""
        dt = self.nav_dt_s
        for i in np.flatnonzero(self.gnss_fault):
            if self.gnss_fault[i] == 2:                # FAILURE_TYPE_STUCK
                self.pos_m[i], self.vel_m_s[i] = pos_prev[i], vel_prev[i]
            else:
                v = vel_prev[i] + self.acc_m_s2[i] * dt
                self.pos_m[i] = pos_prev[i] + 0.5 * (vel_prev[i] + v) * dt
                self.vel_m_s[i] = v

    def update_att(self, truth: WorldState) -> None:
        """Attitude (small random rotation) and gyro (white) estimate: one draw (N, 6), then
        the compiled `attitude_estimate` (fresh output arrays each tick)."""
        attitude_estimate(*self.att_args(truth))

    def att_args(self, truth: WorldState) -> tuple:
        """`attitude_estimate`'s arguments (this tick's noise drawn) with fresh output arrays, which
        become the estimate: call the kernel on them before anything reads it."""
        nz, n = self.noise, self.n
        noise = self.rng.standard_normal((n, 6))
        q, bz, yaw, rates = np.empty((n, 4)), np.empty((n, 3)), np.empty(n), np.empty((n, 3))
        self.quat_wxyz, self.body_z, self.yaw_rad, self.rates_rad_s = q, bz, yaw, rates
        return (np.ascontiguousarray(truth.robot_quat_xyzw, dtype=float),
                np.ascontiguousarray(truth.robot_omega_rad_s, dtype=float), noise,
                nz.att_white_rad, nz.gyro_white_rad_s, q, bz, yaw, rates)


@njit(cache=True)
def nav_estimate(pos_t, vel_t, acc_t, r, phi, gm_drive, pos_w, vel_w, acc_w, pos_err, pos_out, vel_out, acc_out):
    """update_nav's arithmetic: r (N, 12) standard normal draws (Gauss-Markov drive, position,
    velocity, acceleration white noise); pos_err (N, 3) updated in place."""
    for i in range(r.shape[0]):
        for k in range(3):
            e = phi * pos_err[i, k] + gm_drive * r[i, k]
            pos_err[i, k] = e
            pos_out[i, k] = pos_t[i, k] + e + pos_w * r[i, 3 + k]
            vel_out[i, k] = vel_t[i, k] + vel_w * r[i, 6 + k]
            acc_out[i, k] = acc_t[i, k] + acc_w * r[i, 9 + k]


@njit(cache=True)
def attitude_estimate(q_xyzw, omega, noise, att_sigma, gyro_sigma, q_out, bz_out, yaw_out, rates_out):
    """Normalised truth quaternion (PyBullet x, y, z, w), rotated by the noise draw, canonical
    (w >= 0, w x y z); its body z axis and yaw; gyro = truth + white noise. noise (N, 6):
    attitude (3), gyro (3) standard normal draws."""
    for i in range(q_xyzw.shape[0]):
        w, x, y, z = q_xyzw[i, 3], q_xyzw[i, 0], q_xyzw[i, 1], q_xyzw[i, 2]
        nq = math.sqrt(w * w + x * x + y * y + z * z)
        if nq > 0:
            w, x, y, z = w / nq, x / nq, y / nq, z / nq
        if att_sigma > 0:
            dx, dy, dz = att_sigma * noise[i, 0], att_sigma * noise[i, 1], att_sigma * noise[i, 2]
            ang = math.sqrt(dx * dx + dy * dy + dz * dz)
            half = 0.5 * ang
            s = math.sin(half) / ang if ang > 1e-12 else 0.5
            w, x, y, z = qmul(w, x, y, z, math.cos(half), s * dx, s * dy, s * dz)
        w, x, y, z = qunit_pos(w, x, y, z)
        q_out[i, 0], q_out[i, 1], q_out[i, 2], q_out[i, 3] = w, x, y, z
        bz_out[i, 0], bz_out[i, 1], bz_out[i, 2] = qbody_z(w, x, y, z)
        yaw_out[i] = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        for k in range(3):
            rates_out[i, k] = omega[i, k] + gyro_sigma * noise[i, 3 + k]
