"""PX4 multicopter position control (PositionControl.cpp structure) for N vehicles.

Inputs are per-vehicle setpoint arrays in ENU where NaN means "not set" per component:
- position P -> velocity setpoint (added to any velocity feed-forward), velocity clamped by
  MPC_XY_VEL_MAX (the position part has priority, ControlMath::constrainXY) and
  MPC_Z_VEL_MAX_UP (or the smooth-takeoff limit) / MPC_Z_VEL_MAX_DN;
- velocity PID (D on the MPC_VELD_LP low-passed acceleration estimate) -> acceleration
  setpoint (added to any acceleration feed-forward);
- acceleration -> thrust vector: the acceleration setpoint excludes gravity; the body z axis
  follows (a_x, a_y, g) (horizontal/vertical decoupled, PX4 default), is tilt-limited by
  MPC_TILTMAX_AIR, and the collective thrust is (a_z + g) / g * hover_thrust projected on it,
  clamped to [MPC_THR_MIN, MPC_THR_MAX] with vertical priority (MPC_THR_XY_MARG kept for
  horizontal), tracking anti-windup horizontally and conditional integration vertically;
- thrust vector and yaw setpoint -> attitude setpoint (ControlMath::thrustToAttitude).
So: position only, velocity only, acceleration only and pos+vel+acc feed-forward all work the
way PX4 offboard does. One compiled step (`position_control`, then `_thrust_to_attitude`) at
the navigation rate; NaN handling as PX4 addIfNotNan.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from protocol.jit_cache import refresh_if_stale
from sim.autopilot import hover_thrust_estimator, jit
from sim.autopilot.hover_thrust_estimator import G_M_S2
from sim.autopilot.jit import njit, qunit_pos
from sim.autopilot.params import ParamTable

refresh_if_stale(__file__, jit.__file__, hover_thrust_estimator.__file__)   # qunit_pos, G_M_S2 compiled in


class PosCtlGains(NamedTuple):
    """(N,) arrays: PX4 parameters by their (lower-case) names, and the MPC_VELD_LP filter
    factor of one navigation period."""
    mpc_xy_p: np.ndarray
    mpc_z_p: np.ndarray
    mpc_xy_vel_p_acc: np.ndarray
    mpc_z_vel_p_acc: np.ndarray
    mpc_xy_vel_i_acc: np.ndarray
    mpc_z_vel_i_acc: np.ndarray
    mpc_xy_vel_d_acc: np.ndarray
    mpc_z_vel_d_acc: np.ndarray
    veld_alpha: np.ndarray
    mpc_xy_vel_max: np.ndarray
    mpc_z_vel_max_dn: np.ndarray
    mpc_thr_min: np.ndarray
    mpc_thr_max: np.ndarray
    mpc_thr_xy_marg: np.ndarray

    @classmethod
    def from_table(cls, p: ParamTable, dt_s: float) -> "PosCtlGains":
        fc = p["MPC_VELD_LP"]
        alpha = np.where(fc > 0, 1.0 - np.exp(-2 * np.pi * fc * dt_s), 1.0)
        return cls(*(alpha if f == "veld_alpha" else np.ascontiguousarray(p[f.upper()], dtype=float)
                     for f in cls._fields))


def hover_thrust_in_use(p: ParamTable, hte_estimate: np.ndarray) -> np.ndarray:
    """The hover thrust the controller uses: the HTE estimate where MPC_USE_HTE=1, else
    MPC_THR_HOVER (a fresh array)."""
    out = np.empty(p["MPC_USE_HTE"].shape[0])
    hover_in_use(p["MPC_USE_HTE"], p["MPC_THR_HOVER"], np.ascontiguousarray(hte_estimate, dtype=float), out)
    return out


@njit(cache=True)
def hover_in_use(use_hte, thr_hover, hte_estimate, out):
    """hover_thrust_in_use into out (N,)."""
    for i in range(out.shape[0]):
        out[i] = hte_estimate[i] if use_hte[i] > 0.5 else thr_hover[i]


class PositionControl:
    """State: velocity integrator `vel_int` (N, 3) [m/s^2], low-passed velocity derivative
    `vel_dot` (N, 3), the hover thrust in use. Outputs of the last update: `vel_sp`, `acc_sp`,
    `thr_sp` (N, 3) (thrust vector, normalised, ENU up positive), `collective` (N,) = |thr_sp|,
    `att_sp` (N, 4) wxyz."""

    def __init__(self, n: int, dt_s: float, params: ParamTable, hover_thrust: np.ndarray):
        self.n, self.dt_s, self.p = n, dt_s, params
        self.vel_int = np.zeros((n, 3))
        self.vel_dot = np.zeros((n, 3))
        self.hover_thrust = np.array(hover_thrust, dtype=float).reshape(n)
        self.vel_sp = np.zeros((n, 3))
        self.acc_sp = np.zeros((n, 3))
        self.thr_sp = np.zeros((n, 3))
        self.collective = np.zeros(n)
        self.att_sp = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self._gains_version, self._gains, self._tilt = -1, None, None

    def current_gains(self) -> tuple[PosCtlGains, np.ndarray]:
        """The gains and MPC_TILTMAX_AIR in rad (N,), rebuilt only when a parameter changes."""
        p = self.p
        if self._gains_version != p.version:
            self._gains, self._tilt = PosCtlGains.from_table(p, self.dt_s), np.radians(p["MPC_TILTMAX_AIR"])
            self._gains_version = p.version
        return self._gains, self._tilt

    def reset(self, mask: np.ndarray) -> None:
        self.vel_int[mask] = 0.0

    def set_hover_thrust(self, new: np.ndarray) -> None:
        """Bumpless change of hover thrust (PX4 PositionControl::updateHoverThrust): the vertical
        integrator is moved by all it takes to keep the thrust of the last acceleration setpoint
        unchanged, so a new estimate re-partitions the thrust between hover thrust and
        integrator and never steps it; a load change is taken up by the velocity PID alone."""
        if new.shape != self.hover_thrust.shape:
            raise ValueError(f"hover thrust of shape {new.shape}: expected ({self.n},)")
        hover_thrust_shift(new, self.hover_thrust, self.acc_sp, self.vel_int)
        self.hover_thrust = new

    def takeoff_climb_limit(self, t_s: float, in_ramp: np.ndarray, takeoff_t: np.ndarray,
                            takeoff_mode: np.ndarray) -> np.ndarray:
        """(N,) upward velocity limit: MPC_Z_VEL_MAX_UP, or during the smooth-takeoff ramp (PX4
        Takeoff::updateRamp) a limit rising from the value that gives zero thrust
        (-g / MPC_Z_VEL_P_ACC) to the climb rate (MPC_TKO_SPEED in TAKEOFF) over MPC_TKO_RAMP_T."""
        p = self.p
        out = np.empty(self.n)
        climb_limit(t_s, in_ramp, takeoff_t, takeoff_mode, p["MPC_Z_VEL_MAX_UP"], p["MPC_TKO_SPEED"],
                    p["MPC_Z_VEL_P_ACC"], p["MPC_TKO_RAMP_T"], out)
        return out

    def update(self, pos: np.ndarray, vel: np.ndarray, acc_meas: np.ndarray, pos_sp: np.ndarray, vel_ff: np.ndarray,
               acc_ff: np.ndarray, yaw_sp: np.ndarray, body_z: np.ndarray, vz_up_limit: np.ndarray,
               reset: np.ndarray, idle: np.ndarray) -> None:
        """One navigation step. pos, vel, acc_meas (N, 3) estimate; pos_sp, vel_ff, acc_ff (N, 3)
        setpoints (NaN: not set); yaw_sp (N,); body_z (N, 3) current body z axis (the attitude
        setpoint keeps it while idle); vz_up_limit (N,) (`takeoff_climb_limit`); reset (N,)
        bool: integrator held at zero (takeoff ramp); idle (N,) bool: zero thrust."""
        n = self.n
        gains, tilt = self.current_gains()
        vel_sp, acc_sp, thr, coll, att = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n), np.empty((n, 4))
        control_step(pos, vel, acc_meas, pos_sp, vel_ff, acc_ff, self.hover_thrust, tilt, vz_up_limit, gains, self.dt_s,
                     reset, idle, self.vel_int, self.vel_dot, np.ascontiguousarray(body_z, dtype=float),
                     np.ascontiguousarray(yaw_sp, dtype=float), vel_sp, acc_sp, thr, coll, att)
        self.vel_sp, self.acc_sp, self.thr_sp, self.collective, self.att_sp = vel_sp, acc_sp, thr, coll, att


@njit(cache=True)
def climb_limit(t, in_ramp, takeoff_t, takeoff_mode, vz_max_up, tko_speed, z_vel_p_acc, ramp_t, out):
    """takeoff_climb_limit into out (N,): MPC_Z_VEL_MAX_UP, or on the ramp from -g / MPC_Z_VEL_P_ACC
    to the climb rate over MPC_TKO_RAMP_T."""
    for i in range(out.shape[0]):
        if in_ramp[i]:
            target = tko_speed[i] if takeoff_mode[i] else vz_max_up[i]
            v0 = -G_M_S2 / z_vel_p_acc[i]
            frac = min(max((t - takeoff_t[i]) / max(ramp_t[i], 1e-6), 0.0), 1.0)
            out[i] = v0 + (target - v0) * frac
        else:
            out[i] = vz_max_up[i]


@njit(cache=True)
def control_step(pos, vel, acc_meas, pos_sp, vel_ff, acc_ff, hover, tilt_max, vz_up, g_, dt, reset, idle, vel_int,
                 vel_dot, body_z, yaw_sp, vel_sp_out, acc_sp_out, thr_out, coll_out, att_out):
    """PositionControl.update's step: `position_control`, then the attitude setpoint of the thrust
    vector (of the current body z axis where idle) and yaw_sp."""
    position_control(pos, vel, acc_meas, pos_sp, vel_ff, acc_ff, hover, tilt_max, vz_up, g_, dt, reset, idle,
                     vel_int, vel_dot, vel_sp_out, acc_sp_out, thr_out, coll_out)
    sel = np.empty((thr_out.shape[0], 3))
    for i in range(thr_out.shape[0]):
        for k in range(3):
            sel[i, k] = body_z[i, k] if idle[i] else thr_out[i, k]
    _thrust_to_attitude(sel, yaw_sp, att_out)


@njit(cache=True, error_model="numpy")
def hover_thrust_shift(new, old, acc_sp, vel_int):
    """set_hover_thrust's move of the vertical integrator, for every vehicle once any hover thrust
    differs (as np.array_equal decides: NaN differs); vel_int (N, 3) updated in place. ENU form
    of PX4's a_sp' = (a_sp - g) Th / Th' + g (NED)."""
    n = new.shape[0]
    same = True
    for i in range(n):
        same = same and new[i] == old[i]
    if same:
        return
    for i in range(n):
        a, vi = acc_sp[i, 2], vel_int[i, 2]
        shift = (a + G_M_S2) * old[i] / new[i] - G_M_S2 - a
        vel_int[i, 2] = vi + shift


def thrust_to_attitude(thr: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """PX4 ControlMath::thrustToAttitude in ENU/FLU: body z along the thrust vector (up where it
    is ~0), body x as close to heading `yaw_rad` as the tilt allows. Returns (N, 4) wxyz, w >= 0."""
    q = np.empty((thr.shape[0], 4))
    _thrust_to_attitude(np.ascontiguousarray(thr, dtype=float), np.ascontiguousarray(yaw_rad, dtype=float), q)
    return q


@njit(cache=True)
def _add_if_not_nan(sp, add):
    if sp != sp:
        return add
    if add != add:
        return sp
    return sp + add


@njit(cache=True)
def _zn(x):
    return x if x == x else 0.0


@njit(cache=True)
def _constrain_xy(v0x, v0y, v1x, v1y, vmax):
    """ControlMath::constrainXY: |v0 + v1| <= vmax, v0 kept whole when it fits."""
    tx, ty = v0x + v1x, v0y + v1y
    if math.sqrt(tx * tx + ty * ty) <= vmax:
        return tx, ty
    n0 = math.sqrt(v0x * v0x + v0y * v0y)
    if n0 >= vmax:
        k = vmax / (n0 if n0 > 0 else 1.0)
        return v0x * k, v0y * k
    a = v1x * v1x + v1y * v1y
    b = 2.0 * (v0x * v1x + v0y * v1y)
    c = n0 * n0 - vmax * vmax
    disc = max(b * b - 4 * a * c, 0.0)
    s = (-b + math.sqrt(disc)) / (2 * a) if a > 1e-12 else 0.0
    s = min(max(s, 0.0), 1.0)
    return v0x + s * v1x, v0y + s * v1y


@njit(cache=True)
def position_control(pos, vel, acc_meas, pos_sp, vel_ff, acc_ff, hover, tilt_max, vz_up, g_, dt, reset, idle,
                     vel_int, vel_dot, vel_sp_out, acc_sp_out, thr_out, coll_out):
    """P -> PID -> tilt-limited thrust vector per vehicle (g_: `PosCtlGains`); vel_int and
    vel_dot updated in place; afterwards the integrator is zeroed where reset (takeoff ramp) or
    idle, and the thrust is zero where idle."""
    g = G_M_S2
    vsp, vpos0, err, acc = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for i in range(pos.shape[0]):
        gp = (g_.mpc_xy_p[i], g_.mpc_xy_p[i], g_.mpc_z_p[i])
        gvp = (g_.mpc_xy_vel_p_acc[i], g_.mpc_xy_vel_p_acc[i], g_.mpc_z_vel_p_acc[i])
        gvi = (g_.mpc_xy_vel_i_acc[i], g_.mpc_xy_vel_i_acc[i], g_.mpc_z_vel_i_acc[i])
        gvd = (g_.mpc_xy_vel_d_acc[i], g_.mpc_xy_vel_d_acc[i], g_.mpc_z_vel_d_acc[i])
        alpha = g_.veld_alpha[i]
        for k in range(3):
            vel_dot[i, k] += alpha * (acc_meas[i, k] - vel_dot[i, k])
            vp = (pos_sp[i, k] - pos[i, k]) * gp[k]
            vsp[k] = _add_if_not_nan(vel_ff[i, k], vp)
            vpos0[k] = _zn(vp)
        if vsp[0] == vsp[0] and vsp[1] == vsp[1]:
            vsp[0], vsp[1] = _constrain_xy(vpos0[0], vpos0[1], _zn(vsp[0] - vpos0[0]), _zn(vsp[1] - vpos0[1]),
                                           g_.mpc_xy_vel_max[i])
        if vsp[2] == vsp[2]:
            vsp[2] = min(max(vsp[2], -g_.mpc_z_vel_max_dn[i]), vz_up[i])
        for k in range(3):
            vel_sp_out[i, k] = vsp[k]
            err[k] = vsp[k] - vel[i, k]
            acc_vel = err[k] * gvp[k] + vel_int[i, k] - vel_dot[i, k] * gvd[k]
            acc[k] = _zn(_add_if_not_nan(acc_ff[i, k], acc_vel))
            acc_sp_out[i, k] = acc[k]
        # acceleration -> thrust: body z along (a_x, a_y, g), tilt-limited
        nb = math.sqrt(acc[0] * acc[0] + acc[1] * acc[1] + g * g)
        bx, by, bz = acc[0] / nb, acc[1] / nb, g / nb
        dot = min(max(bz, -1.0), 1.0)
        ang = min(math.acos(dot), tilt_max[i])
        rx, ry, rz = bx - dot * 0.0, by - dot * 0.0, bz - dot * 1.0
        rn = math.sqrt(rx * rx + ry * ry + rz * rz)
        if rn < 1e-7:
            rx, ry, rz = 1.0, 0.0, 0.0
        else:
            rx, ry, rz = rx / rn, ry / rn, rz / rn
        ca, sa = math.cos(ang), math.sin(ang)
        bx, by, bz = ca * 0.0 + sa * rx, ca * 0.0 + sa * ry, ca * 1.0 + sa * rz
        thr_min, thr_max = g_.mpc_thr_min[i], g_.mpc_thr_max[i]
        coll = max((acc[2] + g) * (hover[i] / g) / bz, thr_min)
        tx, ty, tz = bx * coll, by * coll, bz * coll
        ez = _zn(err[2])
        if (tz <= thr_min and ez <= 0) or (tz >= thr_max and ez >= 0):
            ez = 0.0
        # vertical priority, MPC_THR_XY_MARG kept for horizontal
        txy_n = math.sqrt(tx * tx + ty * ty)
        alloc_h = min(txy_n, g_.mpc_thr_xy_marg[i])
        tz = min(tz, math.sqrt(max(thr_max ** 2 - alloc_h ** 2, 0.0)))
        txy_max = math.sqrt(max(thr_max ** 2 - tz ** 2, 0.0))
        if txy_n > txy_max:
            sc = txy_max / (txy_n if txy_n > 0 else 1.0)
            tx, ty = tx * sc, ty * sc
        # tracking anti-windup horizontally
        px, py = tx * (g / hover[i]), ty * (g / hover[i])
        arw = 2.0 / g_.mpc_xy_vel_p_acc[i]
        lx, ly = acc[0], acc[1]
        if acc[0] ** 2 + acc[1] ** 2 > px ** 2 + py ** 2:
            lx, ly = px, py
        e = (_zn(err[0] - arw * (acc[0] - lx)), _zn(err[1] - arw * (acc[1] - ly)), ez)
        for k in range(3):
            vel_int[i, k] += e[k] * gvi[k] * dt
        vel_int[i, 2] = min(max(vel_int[i, 2], -g), g)
        if reset[i] or idle[i]:
            vel_int[i, 0], vel_int[i, 1], vel_int[i, 2] = 0.0, 0.0, 0.0
        if idle[i]:
            tx, ty, tz = 0.0, 0.0, 0.0
        thr_out[i, 0], thr_out[i, 1], thr_out[i, 2] = tx, ty, tz
        coll_out[i] = math.sqrt(tx * tx + ty * ty + tz * tz)


@njit(cache=True)
def _thrust_to_attitude(thr, yaw, q_out):
    """ControlMath::thrustToAttitude (ENU/FLU): body z along thr, body x towards yaw; wxyz, w >= 0."""
    for i in range(thr.shape[0]):
        tx, ty, tz = thr[i, 0], thr[i, 1], thr[i, 2]
        n = math.sqrt(tx * tx + ty * ty + tz * tz)
        if n > 1e-6:
            zx, zy, zz = tx / n, ty / n, tz / n
        else:
            zx, zy, zz = 0.0, 0.0, 1.0
        cx, cy, cz = -math.sin(yaw[i]), math.cos(yaw[i]), 0.0
        xx, xy, xz = cy * zz - cz * zy, cz * zx - cx * zz, cx * zy - cy * zx
        nx = math.sqrt(xx * xx + xy * xy + xz * xz)
        if nx > 1e-9:
            xx, xy, xz = xx / nx, xy / nx, xz / nx
        yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
        # rotation matrix with columns x, y, z: r[a][b] = column b, component a
        r00, r01, r02 = xx, yx, zx
        r10, r11, r12 = xy, yy, zy
        r20, r21, r22 = xz, yz, zz
        tr = r00 + r11 + r22
        best, k = tr, 0
        if r00 > best:
            best, k = r00, 1
        if r11 > best:
            best, k = r11, 2
        if r22 > best:
            k = 3
        if k == 0:
            s = math.sqrt(max(1.0 + tr, 1e-12)) * 2
            w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
        elif k == 1:
            s = math.sqrt(max(1.0 + r00 - r11 - r22, 1e-12)) * 2
            w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
        elif k == 2:
            s = math.sqrt(max(1.0 - r00 + r11 - r22, 1e-12)) * 2
            w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
        else:
            s = math.sqrt(max(1.0 - r00 - r11 + r22, 1e-12)) * 2
            w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
        w, x, y, z = qunit_pos(w, x, y, z)
        q_out[i, 0], q_out[i, 1], q_out[i, 2], q_out[i, 3] = w, x, y, z
