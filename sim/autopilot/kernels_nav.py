"""numba kernels for the navigation-rate part (EKF2 rate, every `nav_every` ticks): position
control (PositionControl.update, incl. the bank's ramp/idle resets) and thrust_to_attitude.

Plain loops over vehicles, float64, the same formulas and order as the numpy reference in
position_control.py (the readable specification, checked against these kernels in the tests).
NaN in a setpoint component means "not set", exactly as there (PX4 addIfNotNan).
The kernels.py helper compiled in (_qunit_pos) is covered by protocol.jit_cache.refresh_if_stale.
"""
from __future__ import annotations

import math

import numpy as np

from sim.autopilot.api import FlightMode, LandedState
from sim.autopilot.hover_thrust_estimator import G_M_S2
from protocol.jit_cache import refresh_if_stale
from sim.autopilot import kernels as _helpers
from sim.autopilot.kernels import _qunit_pos, njit

refresh_if_stale(__file__, _helpers.__file__)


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
def position_control(pos, vel, acc_meas, pos_sp, vel_ff, acc_ff, hover, tilt_max, vz_up, gains, dt, reset, idle,
                     vel_int, vel_dot, vel_sp_out, acc_sp_out, thr_out, coll_out):
    """PositionControl.update for all vehicles. gains (N, 14): MPC_ XY_P, Z_P, XY_VEL_P_ACC,
    Z_VEL_P_ACC, XY_VEL_I_ACC, Z_VEL_I_ACC, XY_VEL_D_ACC, Z_VEL_D_ACC, the MPC_VELD_LP filter
    factor, XY_VEL_MAX, Z_VEL_MAX_DN, THR_MIN, THR_MAX, THR_XY_MARG (see `nav_gains`).
    After the update: integrator zeroed where reset (takeoff ramp, idle), thrust zero where idle."""
    g = G_M_S2
    vsp, vpos0, err, acc = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for i in range(pos.shape[0]):
        gp = (gains[i, 0], gains[i, 0], gains[i, 1])
        gvp = (gains[i, 2], gains[i, 2], gains[i, 3])
        gvi = (gains[i, 4], gains[i, 4], gains[i, 5])
        gvd = (gains[i, 6], gains[i, 6], gains[i, 7])
        alpha = gains[i, 8]
        for k in range(3):
            vel_dot[i, k] += alpha * (acc_meas[i, k] - vel_dot[i, k])
            vp = (pos_sp[i, k] - pos[i, k]) * gp[k]
            vsp[k] = _add_if_not_nan(vel_ff[i, k], vp)
            vpos0[k] = _zn(vp)
        if vsp[0] == vsp[0] and vsp[1] == vsp[1]:
            vsp[0], vsp[1] = _constrain_xy(vpos0[0], vpos0[1], _zn(vsp[0] - vpos0[0]), _zn(vsp[1] - vpos0[1]),
                                           gains[i, 9])
        if vsp[2] == vsp[2]:
            vsp[2] = min(max(vsp[2], -gains[i, 10]), vz_up[i])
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
        thr_min, thr_max = gains[i, 11], gains[i, 12]
        coll = max((acc[2] + g) * (hover[i] / g) / bz, thr_min)
        tx, ty, tz = bx * coll, by * coll, bz * coll
        ez = _zn(err[2])
        if (tz <= thr_min and ez <= 0) or (tz >= thr_max and ez >= 0):
            ez = 0.0
        # vertical priority, MPC_THR_XY_MARG kept for horizontal
        txy_n = math.sqrt(tx * tx + ty * ty)
        alloc_h = min(txy_n, gains[i, 13])
        tz = min(tz, math.sqrt(max(thr_max ** 2 - alloc_h ** 2, 0.0)))
        txy_max = math.sqrt(max(thr_max ** 2 - tz ** 2, 0.0))
        if txy_n > txy_max:
            sc = txy_max / (txy_n if txy_n > 0 else 1.0)
            tx, ty = tx * sc, ty * sc
        # tracking anti-windup horizontally
        px, py = tx * (g / hover[i]), ty * (g / hover[i])
        arw = 2.0 / gains[i, 2]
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
def thrust_to_attitude(thr, yaw, q_out):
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
        w, x, y, z = _qunit_pos(w, x, y, z)
        q_out[i, 0], q_out[i, 1], q_out[i, 2], q_out[i, 3] = w, x, y, z


def nav_gains(p, dt_s: float) -> np.ndarray:
    """(N, 14) gain table for `position_control` from the ParamTable `p` (numpy, rebuilt by the
    caller only when a parameter changes)."""
    fc = p["MPC_VELD_LP"]
    alpha = np.where(fc > 0, 1.0 - np.exp(-2 * np.pi * fc * dt_s), 1.0)
    cols = [p[k] for k in ("MPC_XY_P", "MPC_Z_P", "MPC_XY_VEL_P_ACC", "MPC_Z_VEL_P_ACC", "MPC_XY_VEL_I_ACC",
                           "MPC_Z_VEL_I_ACC", "MPC_XY_VEL_D_ACC", "MPC_Z_VEL_D_ACC")]
    cols += [alpha] + [p[k] for k in ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_DN", "MPC_THR_MIN", "MPC_THR_MAX",
                                      "MPC_THR_XY_MARG")]
    return np.ascontiguousarray(np.stack(cols, axis=1), dtype=float)


@njit(cache=True)
def hover_thrust_estimator(in_air, acc_z, thrust_z, vel, lag_a, dt, hp, h_lim, h_old, h_out, lagged, var, acc_var,
                           resid_mean, innovation, test_ratio, lp_tau_s):
    """HoverThrustEstimator.update for all vehicles (state arrays updated in place, the new
    estimate written to h_out). hp (N, 5): HTE_HT_NOISE, HTE_ACC_GATE, HTE_HT_ERR_INIT,
    HTE_VXY_THR, HTE_VZ_THR; h_lim = (HOVER_MIN, HOVER_MAX)."""
    g = G_M_S2
    alpha = dt / (lp_tau_s + dt)
    for i in range(acc_z.shape[0]):
        lagged[i] += lag_a * (thrust_z[i] - lagged[i])
        tz, h = lagged[i], h_old[i]
        slow = math.hypot(vel[i, 0], vel[i, 1]) < hp[i, 3] and abs(vel[i, 2]) < hp[i, 4]
        active = in_air[i] and slow and tz > 0.0
        v = var[i] + (hp[i, 0] ** 2) * dt
        jac = -g * tz / (h * h)
        implied = (resid_mean[i] / (jac if abs(jac) > 1e-6 else -1e-6)) ** 2
        if active:
            v = max(v, min(implied, hp[i, 2] ** 2))
        innov = acc_z[i] - (g * tz / h - g)
        s = jac * v * jac + acc_var[i]
        ratio = innov * innov / (hp[i, 1] ** 2 * s)
        ok = active and ratio < 1.0
        k = v * jac / s
        if ok:
            h = min(max(h + k * innov, h_lim[0]), h_lim[1])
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


_ON_GROUND, _IN_AIR, _LS_TAKEOFF, _LANDING = (int(LandedState.ON_GROUND), int(LandedState.IN_AIR),
                                              int(LandedState.TAKEOFF), int(LandedState.LANDING))
_TAKEOFF, _LOITER, _LAND = int(FlightMode.TAKEOFF), int(FlightMode.LOITER), int(FlightMode.LAND)


@njit(cache=True)
def land_detector(t, armed, landed, mode, latched, takeoff_t, has_flown, ground_t, since, collective, hover,
                  vel_sp_z, vel, rates, pos_z, target_z, cp, ground_contact, landed_now, done, expire):
    """Commander.tick's array part: land detector, takeoff completion, reported landed state,
    auto-disarm timers (state updated in place; the event masks landed_now / done / expire are
    handled in Python). cp (N, 9): MPC_THR_MIN, LNDMC_Z_VEL_MAX, LNDMC_XY_VEL_MAX,
    LNDMC_ROT_MAX [rad/s], MPC_TKO_RAMP_T, LNDMC_TRIG_TIME, NAV_MC_ALT_RAD, COM_DISARM_LAND,
    COM_DISARM_PRFLT."""
    for i in range(armed.shape[0]):
        in_air = armed[i] and landed[i] != _ON_GROUND
        low_thr = collective[i] <= cp[i, 0] + (hover[i] - cp[i, 0]) * 0.3
        still = (abs(vel[i, 2]) < cp[i, 1] and math.hypot(vel[i, 0], vel[i, 1]) < cp[i, 2]
                 and math.sqrt(rates[i, 0] ** 2 + rates[i, 1] ** 2 + rates[i, 2] ** 2) < cp[i, 3])
        vsz = vel_sp_z[i]
        ground_contact[i] = in_air and vsz < -1.1 * cp[i, 1] and still
        in_ramp = latched[i] and t - takeoff_t[i] < cp[i, 4]
        cond = in_air and low_thr and still and not (vsz > 0.0) and not in_ramp
        if cond:
            if since[i] != since[i]:
                since[i] = t
        else:
            since[i] = np.nan
        landed_now[i] = cond and t - since[i] >= cp[i, 5]
        if landed_now[i]:
            landed[i] = _ON_GROUND
            latched[i] = False
            ground_t[i] = t
        if not armed[i]:
            landed[i] = _ON_GROUND
        if not armed[i] or landed[i] != _ON_GROUND:
            ground_t[i] = t
        flying = armed[i] and landed[i] != _ON_GROUND
        done[i] = (flying and mode[i] == _TAKEOFF and abs(pos_z[i] - target_z[i]) < cp[i, 6]
                   and abs(vel[i, 2]) < 0.3)
        m = _LOITER if done[i] else mode[i]
        if flying:
            landed[i] = _LS_TAKEOFF if m == _TAKEOFF else (_LANDING if m == _LAND else _IN_AIR)
        wait = cp[i, 7] if has_flown[i] else cp[i, 8]
        expire[i] = (armed[i] and landed[i] == _ON_GROUND and not latched[i] and wait >= 0
                     and t - ground_t[i] >= wait)


_MANUAL, _POSCTL, _OFFBOARD = int(FlightMode.MANUAL), int(FlightMode.POSCTL), int(FlightMode.OFFBOARD)


@njit(cache=True)
def flight_tasks(dt, mode, armed, landed, latched, mode_changed, in_ramp, pos, yaw, hold_pos, tko_target, land_xy,
                 s_pos, s_vel, s_acc, s_yaw, s_yaw_rate, tp, tko_ramp_z, yaw_sp, pos_sp, vel_sp, acc_sp, yaw_rate_ff,
                 want):
    """FlightTasks.update for all vehicles (setpoints NaN = not set; tko_ramp_z and yaw_sp
    updated in place). tp (N, 9): MPC_TKO_SPEED, MPC_LAND_ALT1, MPC_LAND_ALT2, MPC_LAND_SPEED,
    MPC_Z_VEL_MAX_DN, TAKEOFF_DECEL_M_S2 and the three takeoff-trigger thresholds (alt, vel, acc)."""
    nan = np.nan
    for i in range(mode.shape[0]):
        m = mode[i]
        idle = not armed[i] or (landed[i] == _ON_GROUND and not latched[i])
        for k in range(3):
            pos_sp[i, k], vel_sp[i, k], acc_sp[i, k] = nan, nan, nan
        if m == _LOITER or m == _POSCTL or m == _MANUAL:
            for k in range(3):
                pos_sp[i, k], vel_sp[i, k] = hold_pos[i, k], 0.0
        elif m == _TAKEOFF:
            if idle or mode_changed[i] or in_ramp[i]:
                tko_ramp_z[i] = pos[i, 2]
            tz = tko_target[i, 2]
            climbing = not idle and (tko_ramp_z[i] < tz or in_ramp[i])
            v_climb = min(tp[i, 0], math.sqrt(2.0 * tp[i, 5] * max(tz - tko_ramp_z[i], 0.0)))
            v_climb = max(v_climb, 0.1)
            if climbing:
                tko_ramp_z[i] = min(tko_ramp_z[i] + v_climb * dt, tz)
            pos_sp[i, 0], pos_sp[i, 1] = tko_target[i, 0], tko_target[i, 1]
            pos_sp[i, 2] = tz if idle else tko_ramp_z[i]
            vel_sp[i, 0], vel_sp[i, 1] = 0.0, 0.0
            vel_sp[i, 2] = v_climb if climbing else 0.0
        elif m == _LAND:
            a1, a2 = tp[i, 1], tp[i, 2]
            frac = min(max((pos[i, 2] - a2) / max(a1 - a2, 1e-3), 0.0), 1.0)
            v_land = tp[i, 3] + frac * max(tp[i, 4] - tp[i, 3], 0.0)
            pos_sp[i, 0], pos_sp[i, 1] = land_xy[i, 0], land_xy[i, 1]
            vel_sp[i, 0], vel_sp[i, 1], vel_sp[i, 2] = 0.0, 0.0, -v_land
        elif m == _OFFBOARD:
            for k in range(3):
                pos_sp[i, k], vel_sp[i, k], acc_sp[i, k] = s_pos[i, k], s_vel[i, k], s_acc[i, k]
        off = m == _OFFBOARD
        yaw_cmd = off and math.isfinite(s_yaw[i])
        rate_cmd = off and not yaw_cmd and math.isfinite(s_yaw_rate[i])
        y = yaw[i] if idle or (mode_changed[i] and not yaw_cmd) else yaw_sp[i]
        if yaw_cmd:
            y = s_yaw[i]
        if rate_cmd and not idle:
            y = (y + s_yaw_rate[i] * dt + np.pi) % (2 * np.pi) - np.pi
            yaw_rate_ff[i] = s_yaw_rate[i]
        else:
            yaw_rate_ff[i] = 0.0
        yaw_sp[i] = y
        w = pos_sp[i, 2] > pos[i, 2] + tp[i, 6] or vel_sp[i, 2] > tp[i, 7] or acc_sp[i, 2] > tp[i, 8]
        want[i] = w and armed[i] and m != _LAND and m != _MANUAL
