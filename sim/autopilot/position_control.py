"""PX4 multicopter position control (PositionControl.cpp structure), vectorised over vehicles.

Inputs are per-vehicle setpoint arrays in ENU where NaN means "not set" per component:
- position P -> velocity setpoint (added to any velocity feed-forward), velocity clamped by
  MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP / MPC_Z_VEL_MAX_DN;
- velocity PID (D on the low-passed acceleration estimate) -> acceleration setpoint (added to
  any acceleration feed-forward);
- acceleration -> thrust vector: the acceleration setpoint excludes gravity; the body z axis
  follows (a_x, a_y, g) (horizontal/vertical decoupled, PX4 default), is tilt-limited by
  MPC_TILTMAX_AIR, and the collective thrust is (a_z + g) / g * hover_thrust projected on it,
  clamped to [MPC_THR_MIN, MPC_THR_MAX] with vertical priority (MPC_THR_XY_MARG kept for
  horizontal), tracking anti-windup horizontally and conditional integration vertically.
So: position only, velocity only, acceleration only and pos+vel+acc feed-forward all work the
way PX4 offboard does.
"""
from __future__ import annotations

import numpy as np

from sim.autopilot import quat
from sim.autopilot.hover_thrust_estimator import G_M_S2
from sim.autopilot.params import ParamTable

_UP = np.array([0.0, 0.0, 1.0])


def _add_if_not_nan(sp: np.ndarray, add: np.ndarray) -> np.ndarray:
    """PX4 ControlMath::addIfNotNan: NaN setpoint takes the addition; NaN addition changes nothing."""
    return np.where(np.isnan(sp), add, np.where(np.isnan(add), sp, sp + add))


def limit_tilt(body_unit: np.ndarray, max_angle_rad: np.ndarray) -> np.ndarray:
    """Rotate unit vectors (N, 3) towards world up so they tilt at most max_angle (N,)."""
    dot = quat.clip(body_unit[:, 2], -1.0, 1.0)
    angle = np.minimum(np.arccos(dot), max_angle_rad)
    rej = body_unit - dot[:, None] * _UP
    rn = quat.rownorm(rej)
    rej = np.where((rn < 1e-7)[:, None], np.array([1.0, 0.0, 0.0]), rej / np.where(rn < 1e-7, 1.0, rn)[:, None])
    return np.cos(angle)[:, None] * _UP + np.sin(angle)[:, None] * rej


def _constrain_xy(v0: np.ndarray, v1: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """PX4 ControlMath::constrainXY: limit |v0 + v1| to vmax, keeping v0 (priority) whole
    when it fits and scaling v1 down first. v0, v1 (N, 2)."""
    total = v0 + v1
    tn = quat.rownorm(total)
    ok = tn <= vmax
    if ok.all():             # the usual case: nothing to limit (same result as below)
        return total
    n0 = quat.rownorm(v0)
    # v0 alone too big: scale v0 to vmax.
    big0 = n0 >= vmax
    out_big0 = v0 * (vmax / np.where(n0 > 0, n0, 1.0))[:, None]
    # Otherwise find s in [0, 1] with |v0 + s v1| = vmax.
    a = np.add.reduce(v1 * v1, 1)
    b = 2.0 * np.add.reduce(v0 * v1, 1)
    c = n0 * n0 - vmax * vmax
    disc = np.maximum(b * b - 4 * a * c, 0.0)
    s = np.where(a > 1e-12, (-b + np.sqrt(disc)) / (2 * np.where(a > 1e-12, a, 1.0)), 0.0)
    out_s = v0 + quat.clip(s, 0.0, 1.0)[:, None] * v1
    return np.where(ok[:, None], total, np.where(big0[:, None], out_big0, out_s))


class PositionControl:
    """State: velocity integrator (N, 3) [m/s^2], low-passed velocity derivative (N, 3)."""

    def __init__(self, n: int, dt_s: float, params: ParamTable):
        self.n, self.dt_s, self.p = n, dt_s, params
        self.vel_int = np.zeros((n, 3))
        self.vel_dot = np.zeros((n, 3))
        # Outputs of the last update (for telemetry, the HTE and the land detector)
        self.vel_sp = np.zeros((n, 3))
        self.acc_sp = np.zeros((n, 3))
        self.thr_sp = np.zeros((n, 3))      # thrust vector, normalised, ENU (up positive)
        self.collective = np.zeros(n)        # |thr_sp|
        self._alpha_version, self._alpha = -1, None
        self._g_col = np.full(n, G_M_S2)

    def reset(self, mask: np.ndarray) -> None:
        self.vel_int[mask] = 0.0

    def update_hover_thrust(self, old: np.ndarray, new: np.ndarray) -> None:
        """Bumpless change of hover thrust (PX4 updateHoverThrust keeps the thrust unchanged by
        moving the vertical integrator). Unlike PX4 the shift is limited to what the integrator
        already carries (it moves towards zero, never past it): at takeoff with a heavy cable
        share the integrator has absorbed nothing yet, and a full PX4-style shift would wind it
        the wrong way and leave a slow altitude creep."""
        shift = (self.acc_sp[:, 2] + G_M_S2) * old / new - G_M_S2 - self.acc_sp[:, 2]
        vi = self.vel_int[:, 2]
        self.vel_int[:, 2] = np.where(shift < 0, np.maximum(vi + shift, np.minimum(vi, 0.0)),
                                      np.minimum(vi + shift, np.maximum(vi, 0.0)))

    def update(self, pos: np.ndarray, vel: np.ndarray, acc_meas: np.ndarray,
               pos_sp: np.ndarray, vel_ff: np.ndarray, acc_ff: np.ndarray,
               hover_thrust: np.ndarray, tilt_max_rad: np.ndarray, vz_up_limit: np.ndarray | None = None) -> np.ndarray:
        """Return the thrust vector setpoint (N, 3) (normalised, ENU). NaN components of the
        setpoints are "not set"; an axis with nothing set gets zero acceleration.
        vz_up_limit (N,) replaces MPC_Z_VEL_MAX_UP where given (the smooth-takeoff ramp)."""
        p, dt = self.p, self.dt_s
        # Low-pass of the velocity derivative (the EKF's acceleration) for the D term.
        if self._alpha_version != p.version:     # changes only with a parameter set
            fc = p["MPC_VELD_LP"]
            self._alpha = np.where(fc > 0, 1.0 - np.exp(-2 * np.pi * fc * dt), 1.0)[:, None]
            self._alpha_version = p.version
        alpha = self._alpha
        self.vel_dot += alpha * (acc_meas - self.vel_dot)

        # --- position P -> velocity setpoint
        gain_p = p.stack("MPC_XY_P", "MPC_XY_P", "MPC_Z_P")
        vel_sp_pos = (pos_sp - pos) * gain_p
        vel_sp = _add_if_not_nan(vel_ff.copy(), vel_sp_pos)
        vsp_pos0 = quat.zero_nan(vel_sp_pos)
        has_xy = ~np.isnan(vel_sp[:, 0]) & ~np.isnan(vel_sp[:, 1])
        # PX4: the position-loop part has priority over the velocity feed-forward.
        xy = _constrain_xy(vsp_pos0[:, :2], quat.zero_nan(vel_sp[:, :2] - vsp_pos0[:, :2]), p["MPC_XY_VEL_MAX"])
        vel_sp[:, :2] = np.where(has_xy[:, None], xy, vel_sp[:, :2])
        up = p["MPC_Z_VEL_MAX_UP"] if vz_up_limit is None else vz_up_limit
        vel_sp[:, 2] = np.minimum(np.maximum(vel_sp[:, 2], -p["MPC_Z_VEL_MAX_DN"]), up)
        self.vel_sp = vel_sp

        # --- velocity PID -> acceleration setpoint
        gain_vp = p.stack("MPC_XY_VEL_P_ACC", "MPC_XY_VEL_P_ACC", "MPC_Z_VEL_P_ACC")
        gain_vi = p.stack("MPC_XY_VEL_I_ACC", "MPC_XY_VEL_I_ACC", "MPC_Z_VEL_I_ACC")
        gain_vd = p.stack("MPC_XY_VEL_D_ACC", "MPC_XY_VEL_D_ACC", "MPC_Z_VEL_D_ACC")
        vel_err = vel_sp - vel
        acc_vel = vel_err * gain_vp + self.vel_int - self.vel_dot * gain_vd
        acc_sp = quat.zero_nan(_add_if_not_nan(acc_ff.copy(), acc_vel))
        self.acc_sp = acc_sp

        # --- acceleration -> thrust (decoupled: tilt from horizontal acceleration and g)
        body = np.stack([acc_sp[:, 0], acc_sp[:, 1], self._g_col], axis=1)
        body /= quat.rownorm(body, keepdims=True)
        body = limit_tilt(body, tilt_max_rad)
        thrust_up = (acc_sp[:, 2] + G_M_S2) * (hover_thrust / G_M_S2)
        thr_min, thr_max = p["MPC_THR_MIN"], p["MPC_THR_MAX"]
        collective = np.maximum(thrust_up / body[:, 2], thr_min)
        thr = body * collective[:, None]

        # Vertical integrator anti-windup (freeze when the vertical thrust is at a limit).
        ez = quat.zero_nan(vel_err[:, 2])
        ez = np.where(((thr[:, 2] <= thr_min) & (ez <= 0)) | ((thr[:, 2] >= thr_max) & (ez >= 0)), 0.0, ez)

        # Vertical priority with a horizontal margin.
        txy = thr[:, :2]
        txy_n = quat.rownorm(txy)
        alloc_h = np.minimum(txy_n, p["MPC_THR_XY_MARG"])
        tz_max = np.sqrt(np.maximum(thr_max ** 2 - alloc_h ** 2, 0.0))
        thr[:, 2] = np.minimum(thr[:, 2], tz_max)
        txy_max = np.sqrt(np.maximum(thr_max ** 2 - thr[:, 2] ** 2, 0.0))
        scale = np.where(txy_n > txy_max, txy_max / np.where(txy_n > 0, txy_n, 1.0), 1.0)
        thr[:, :2] = txy * scale[:, None]

        # Tracking anti-windup horizontally.
        acc_xy_produced = thr[:, :2] * (G_M_S2 / hover_thrust)[:, None]
        arw = 2.0 / p["MPC_XY_VEL_P_ACC"]
        a_xy = acc_sp[:, :2]
        limited = np.where((np.add.reduce(a_xy ** 2, 1) > np.add.reduce(acc_xy_produced ** 2, 1))[:, None],
                           acc_xy_produced, a_xy)
        exy = quat.zero_nan(vel_err[:, :2] - arw[:, None] * (a_xy - limited))
        err = np.concatenate([exy, ez[:, None]], axis=1)
        self.vel_int += err * gain_vi * dt
        self.vel_int[:, 2] = quat.clip(self.vel_int[:, 2], -G_M_S2, G_M_S2)

        self.thr_sp = thr
        self.collective = quat.rownorm(thr)
        return thr


def thrust_to_attitude(thr: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """PX4 ControlMath::thrustToAttitude in ENU/FLU: body z along the thrust vector, body x as
    close to heading `yaw_rad` as the tilt allows. Returns quaternions (N, 4) wxyz."""
    n = quat.rownorm(thr, keepdims=True)
    bz = np.where(n > 1e-6, thr / np.where(n > 1e-6, n, 1.0), _UP)
    y_c = np.stack([-np.sin(yaw_rad), np.cos(yaw_rad), np.zeros_like(yaw_rad)], axis=1)
    bx = quat.cross(y_c, bz)
    bxn = quat.rownorm(bx, keepdims=True)
    bx = bx / np.where(bxn > 1e-9, bxn, 1.0)
    by = quat.cross(bz, bx)
    r = np.stack([bx, by, bz], axis=2)  # columns
    return quat.from_rotation_matrix(r)
