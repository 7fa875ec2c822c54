"""X-quad control allocation (PX4 ControlAllocationSequentialDesaturation, airmode off),
vectorised: collective thrust + normalised roll/pitch/yaw torque -> 4 motor commands in [0, 1].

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
unsatisfied are flagged for the rate controller's anti-windup.
"""
from __future__ import annotations

import numpy as np

from sim.airframe import Airframe
from sim.autopilot import quat


def effectiveness_unit(af: Airframe) -> np.ndarray:
    """(4, 4): rows [thrust, tau_x, tau_y, tau_z] per unit motor thrust fraction, divided by T_r."""
    r = af.rotor_positions_m()
    return np.stack([np.ones(4), r[:, 1], -r[:, 0], -af.rotor_spin_dirs() * (af.k_m / af.k_f)])


class Mixer:
    def __init__(self, n: int, airframe: Airframe, thrust_scale: np.ndarray):
        self.n = n
        self.B = effectiveness_unit(airframe)
        binv = np.linalg.inv(self.B)
        self._thrust_col = 4.0 * binv[:, 0]                     # collective c -> u (all ~1)
        self._torque_cols = binv[:, 1:] * (0.5 / np.max(np.abs(binv[:, 1:]), axis=0))  # (4, 3)
        # Physical torque (N m) of normalised torque 1 on the nominal airframe.
        t_r = airframe.k_f * airframe.max_rotor_speed_rad_s ** 2
        self.torque_scale_nm = (self.B[1:] @ self._torque_cols).diagonal() * t_r
        self.thrust_scale = np.asarray(thrust_scale, dtype=float).reshape(n)
        self.u_min = (airframe.min_rotor_speed_rad_s / airframe.max_rotor_speed_rad_s) ** 2
        self.u_max = 1.0
        self.motor_cmd = np.zeros((n, 4))
        self.torque_achieved = np.zeros((n, 3))
        self.thrust_achieved = np.zeros(n)
        self.sat_pos = np.zeros((n, 3), dtype=bool)
        self.sat_neg = np.zeros((n, 3), dtype=bool)
        # Per-vehicle allocation columns (constant: thrust_scale is fixed per vehicle).
        inv_s = (1.0 / self.thrust_scale)[:, None]
        self._t_vec = np.broadcast_to(self._thrust_col, (self.n, 4))
        self._roll = self._torque_cols[:, 0] * inv_s
        self._pitch = self._torque_cols[:, 1] * inv_s
        self._yaw = self._torque_cols[:, 2] * inv_s
        self._torque_unit = (self.B[1:] @ self._torque_cols).diagonal().copy()
        self._sp_scale = self.thrust_scale[:, None]

    # --- PX4 desaturation helpers (row-wise) ---------------------------------------------
    @staticmethod
    def _gain(vec: np.ndarray, sp: np.ndarray, lo: float, hi: float) -> np.ndarray:
        valid = np.abs(vec) > 1e-9
        safe = np.where(valid, vec, 1.0)
        k_lo = np.where(valid & (sp < lo), (lo - sp) / safe, 0.0)
        k_hi = np.where(valid & (sp > hi), (hi - sp) / safe, 0.0)
        k = np.concatenate([k_lo, k_hi], axis=1)
        return np.minimum(k.min(axis=1), 0.0) + np.maximum(k.max(axis=1), 0.0)

    def _desaturate(self, sp, vec, lo, hi, reduce_only=False):
        g = self._gain(vec, sp, lo, hi)
        if reduce_only:
            g = np.minimum(g, 0.0)     # ENU thrust vector is +1 per motor: only reduce thrust
        sp = sp + g[:, None] * vec
        g2 = 0.5 * self._gain(vec, sp, lo, hi)
        if reduce_only:
            g2 = np.minimum(g2, 0.0)
        return sp + g2[:, None] * vec

    def update(self, collective: np.ndarray, torque_n: np.ndarray, armed: np.ndarray) -> np.ndarray:
        """collective (N,) normalised thrust in [0, 1]; torque_n (N, 3) normalised torques.
        Returns motor commands (N, 4) in [0, 1]."""
        lo, hi = self.u_min, self.u_max
        t_vec, roll, pitch, yaw = self._t_vec, self._roll, self._pitch, self._yaw
        tq = quat.zero_nan(torque_n)
        sp_rp = collective[:, None] * t_vec + tq[:, :1] * roll + tq[:, 1:2] * pitch
        sp = sp_rp + tq[:, 2:3] * yaw
        # Fast path: nothing out of range, with or without yaw (rows with zero demand just sit
        # at idle after the clip), so every desaturation gain below would be zero. (Checking
        # only the sum with yaw would skip PX4's desaturation of roll/pitch/thrust, which
        # always runs before yaw is mixed, whenever yaw happens to pull a motor back in range.)
        zero_demand = (collective <= 0.0) & ~np.any(tq, axis=1)
        out = ((sp < lo) | (sp > hi)).any(axis=1) | ((sp_rp < lo) | (sp_rp > hi)).any(axis=1)
        if np.any(out & ~zero_demand):
            sp = self._desaturate(sp_rp, t_vec, lo, hi, reduce_only=True)
            sp = self._desaturate(sp, roll, lo, hi)
            sp = self._desaturate(sp, pitch, lo, hi)
            sp = sp + tq[:, 2:3] * yaw
            sp = self._desaturate(sp, yaw, lo, hi + (hi - lo) * 0.15)
            sp = self._desaturate(sp, t_vec, lo, hi, reduce_only=True)
        u = quat.clip(sp, lo, hi)
        u = np.where(armed[:, None], u, 0.0)
        self.motor_cmd = u
        # What was actually allocated (normalised units), for anti-windup flags and telemetry.
        wrench = (u * self._sp_scale) @ self.B.T        # per T_r_nominal
        self.thrust_achieved = wrench[:, 0] / (4.0 * self.thrust_scale)
        self.torque_achieved = wrench[:, 1:] / self._torque_unit
        tol = 1e-3
        self.sat_pos = armed[:, None] & (self.torque_achieved < tq - tol)
        self.sat_neg = armed[:, None] & (self.torque_achieved > tq + tol)
        return u
