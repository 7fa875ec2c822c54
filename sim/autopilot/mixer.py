"""X-quad control allocation (PX4 ControlAllocationSequentialDesaturation, airmode off) for
N vehicles: collective thrust + normalised roll/pitch/yaw torque -> 4 motor commands in [0, 1].

Effectiveness from the airframe: rotor j with thrust fraction u_j (of its full thrust T_r)
gives body force u_j T_r along +z and torque T_r u_j (y_j, -x_j, -dir_j k_m/k_f) (FLU; the
same model as `sim.rotors`). The allocation inverts that matrix. Normalised torque 1 means the
motor differential of +-0.5 on the nominal airframe; a vehicle with a bigger thrust_scale gets
proportionally smaller differentials, so every vehicle sees the same physical torque per unit
demand (as a PX4 vehicle with its CA_ROTOR*_CT set right).

Saturation, PX4 order: thrust is only ever reduced (never raised) to fit roll/pitch; then
roll and pitch are reduced; yaw is mixed last, reduced first (with 15 % headroom above full
throttle), then thrust is reduced once more. Motors never go below idle when armed
(min_rotor_speed: cmd_idle = (w_min/w_max)^2) and are 0 when disarmed. The axes left
unsatisfied are flagged for the rate controller's anti-windup. One compiled step (`mix`),
every autopilot tick.
"""
from __future__ import annotations

import numpy as np

from sim.airframe import Airframe
from sim.autopilot.jit import njit

SAT_TOL = 1e-3                 # torque shortfall flagged as saturated
YAW_HEADROOM = 0.15            # yaw may use 15 % of the command range above full throttle


def effectiveness_unit(af: Airframe) -> np.ndarray:
    """(4, 4): rows [thrust, tau_x, tau_y, tau_z] per unit motor thrust fraction, divided by T_r."""
    r = af.rotor_positions_m()
    return np.stack([np.ones(4), r[:, 1], -r[:, 0], -af.rotor_spin_dirs() * (af.k_m / af.k_f)])


class Mixer:
    """Constant allocation per vehicle; outputs of the last update: `motor_cmd` (N, 4),
    `thrust_achieved` (N,), `torque_achieved` (N, 3) (normalised), `sat_pos` / `sat_neg` (N, 3)."""

    def __init__(self, n: int, airframe: Airframe, thrust_scale: np.ndarray):
        self.n = n
        self.B = effectiveness_unit(airframe)
        binv = np.linalg.inv(self.B)
        self._thrust_col = 4.0 * binv[:, 0]                     # collective c -> u (all ~1)
        torque_cols = binv[:, 1:] * (0.5 / np.max(np.abs(binv[:, 1:]), axis=0))   # (4, 3)
        self._torque_unit = (self.B[1:] @ torque_cols).diagonal().copy()
        # Physical torque (N m) of normalised torque 1 on the nominal airframe.
        self.torque_scale_nm = self._torque_unit * (airframe.k_f * airframe.max_rotor_speed_rad_s ** 2)
        self.thrust_scale = np.asarray(thrust_scale, dtype=float).reshape(n).copy()
        self.u_min = (airframe.min_rotor_speed_rad_s / airframe.max_rotor_speed_rad_s) ** 2
        self.u_max = 1.0
        # Per-vehicle allocation columns (constant: thrust_scale is fixed per vehicle).
        inv_s = (1.0 / self.thrust_scale)[:, None]
        self._roll = np.ascontiguousarray(torque_cols[:, 0] * inv_s)
        self._pitch = np.ascontiguousarray(torque_cols[:, 1] * inv_s)
        self._yaw = np.ascontiguousarray(torque_cols[:, 2] * inv_s)
        self.motor_cmd = np.zeros((n, 4))
        self.torque_achieved = np.zeros((n, 3))
        self.thrust_achieved = np.zeros(n)
        self.sat_pos = np.zeros((n, 3), dtype=bool)
        self.sat_neg = np.zeros((n, 3), dtype=bool)
        # mix()'s constant operands, in its order (collective, torque, armed, idle come first)
        self.allocation = (self._thrust_col, self._roll, self._pitch, self._yaw, self.B, self.thrust_scale,
                           self._torque_unit, self.u_min, self.u_max)

    def update(self, collective: np.ndarray, torque: np.ndarray, armed: np.ndarray, idle: np.ndarray) -> np.ndarray:
        """collective (N,) normalised thrust in [0, 1] (taken as 0 where idle); torque (N, 3)
        normalised (NaN: 0); armed, idle (N,) bool. Returns motor commands (N, 4) in [0, 1]
        (a fresh array each call)."""
        u = np.empty((self.n, 4))
        mix(collective, torque, armed, idle, *self.allocation, u, self.thrust_achieved, self.torque_achieved,
            self.sat_pos, self.sat_neg)
        self.motor_cmd = u
        return u


@njit(cache=True)
def _gain(vec, sp, lo, hi):
    """PX4 computeDesaturationGain for one vehicle (4 motors)."""
    kmin, kmax = 0.0, 0.0
    for j in range(4):
        v = vec[j]
        if abs(v) > 1e-9:
            k_lo = (lo - sp[j]) / v if sp[j] < lo else 0.0
            k_hi = (hi - sp[j]) / v if sp[j] > hi else 0.0
        else:
            k_lo, k_hi = 0.0, 0.0
        kmin = min(kmin, k_lo, k_hi)
        kmax = max(kmax, k_lo, k_hi)
    return kmin + kmax


@njit(cache=True)
def _desaturate(sp, vec, lo, hi, reduce_only):
    """PX4 desaturation along vec (twice: the second pass with half the gain), in place;
    reduce_only: only ever remove (the thrust direction)."""
    g = _gain(vec, sp, lo, hi)
    if reduce_only:
        g = min(g, 0.0)
    for j in range(4):
        sp[j] = sp[j] + g * vec[j]
    g2 = 0.5 * _gain(vec, sp, lo, hi)
    if reduce_only:
        g2 = min(g2, 0.0)
    for j in range(4):
        sp[j] = sp[j] + g2 * vec[j]


@njit(cache=True)
def mix(collective, torque, armed, idle, t_vec, roll, pitch, yaw, b_mat, scale, torque_unit, lo, hi,
        u_out, thrust_ach, torque_ach, sat_pos, sat_neg):
    """Allocation, sequential desaturation (thrust reduced, roll, pitch, then yaw with headroom,
    thrust again), idle/disarm, the achieved wrench and the saturation flags."""
    sp = np.empty(4)
    w = np.empty(4)
    for i in range(collective.shape[0]):
        c = 0.0 if idle[i] else collective[i]
        t0, t1, t2 = torque[i, 0], torque[i, 1], torque[i, 2]
        t0 = 0.0 if t0 != t0 else t0
        t1 = 0.0 if t1 != t1 else t1
        t2 = 0.0 if t2 != t2 else t2
        sat = False
        for j in range(4):
            sp[j] = c * t_vec[j] + t0 * roll[i, j] + t1 * pitch[i, j]
            full = sp[j] + t2 * yaw[i, j]
            sat = sat or full < lo or full > hi or sp[j] < lo or sp[j] > hi
        # Nothing out of range with or without yaw: every desaturation gain is zero (skip).
        zero_demand = c <= 0.0 and t0 == 0.0 and t1 == 0.0 and t2 == 0.0
        if sat and not zero_demand:
            _desaturate(sp, t_vec, lo, hi, True)
            _desaturate(sp, roll[i], lo, hi, False)
            _desaturate(sp, pitch[i], lo, hi, False)
            for j in range(4):
                sp[j] = sp[j] + t2 * yaw[i, j]
            _desaturate(sp, yaw[i], lo, hi + (hi - lo) * YAW_HEADROOM, False)
            _desaturate(sp, t_vec, lo, hi, True)
        else:
            for j in range(4):
                sp[j] = sp[j] + t2 * yaw[i, j]
        for j in range(4):
            u = min(max(sp[j], lo), hi)
            u_out[i, j] = u if armed[i] else 0.0
        for r in range(4):
            w[r] = 0.0
            for j in range(4):
                w[r] += u_out[i, j] * scale[i] * b_mat[r, j]
        thrust_ach[i] = w[0] / (4.0 * scale[i])
        tqs = (t0, t1, t2)
        for k in range(3):
            a = w[k + 1] / torque_unit[k]
            torque_ach[i, k] = a
            sat_pos[i, k] = armed[i] and a < tqs[k] - SAT_TOL
            sat_neg[i, k] = armed[i] and a > tqs[k] + SAT_TOL
