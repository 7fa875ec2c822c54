"""numba kernels for the per-vehicle chain that runs every autopilot tick (250 Hz):
attitude estimate -> attitude control -> rate control -> mixer with PX4 sequential
desaturation. Plain loops over vehicles, float64, the same formulas and order as the numpy
reference classes (`AttitudeControl`, `RateControl`, `Mixer`, `StateEstimator`), which stay
the readable specification and are checked against these kernels in the tests.

numba is a declared dependency; without it the decorator is the identity, so the package still
imports and runs (slowly, as plain Python loops). `cache=True` writes the compiled code next
to this file (or to numba's user cache when that is read-only), so spawned workers load it.
"""
from __future__ import annotations

import math

import numpy as np

try:
    from numba import njit
except ImportError:                      # pragma: no cover - numba is a declared dependency
    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

I_FACTOR_RATE_RAD_S = float(np.radians(400.0))   # RateControl: I gain reduced for big errors
SAT_TOL = 1e-3                                   # mixer: torque shortfall flagged as saturated
YAW_HEADROOM = 0.15                              # mixer: yaw may use 15 % above full throttle


@njit(cache=True)
def _qmul(aw, ax, ay, az, bw, bx, by, bz):
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@njit(cache=True)
def _qunit_pos(w, x, y, z):
    """Normalised quaternion on the w >= 0 hemisphere (the estimator's canonical form)."""
    nq = math.sqrt(w * w + x * x + y * y + z * z)
    if nq > 0:
        w, x, y, z = w / nq, x / nq, y / nq, z / nq
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return w, x, y, z


@njit(cache=True)
def _body_z(w, x, y, z):
    return 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)


@njit(cache=True)
def attitude_estimate(q_xyzw, omega, noise, att_sigma, gyro_sigma, q_out, bz_out, yaw_out, rates_out):
    """StateEstimator attitude part: normalised, noise-rotated, canonical (w >= 0) quaternion,
    its body z axis and yaw; gyro = truth + white noise. noise (N, 6): attitude, gyro draws."""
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
            w, x, y, z = _qmul(w, x, y, z, math.cos(half), s * dx, s * dy, s * dz)
        w, x, y, z = _qunit_pos(w, x, y, z)
        q_out[i, 0], q_out[i, 1], q_out[i, 2], q_out[i, 3] = w, x, y, z
        bz_out[i, 0], bz_out[i, 1], bz_out[i, 2] = _body_z(w, x, y, z)
        yaw_out[i] = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        for k in range(3):
            rates_out[i, k] = omega[i, k] + gyro_sigma * noise[i, 3 + k]


@njit(cache=True)
def attitude_control(q, bz, q_sp, yaw_rate_ff, gains, yaw_w, lim, rate_out):
    """AttitudeControl.update: tilt first, yaw scaled by MC_YAW_WEIGHT, yaw-rate feed-forward."""
    for i in range(q.shape[0]):
        qw, qx, qy, qz = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        sw, sx, sy, sz = q_sp[i, 0], q_sp[i, 1], q_sp[i, 2], q_sp[i, 3]
        ax, ay, az = bz[i, 0], bz[i, 1], bz[i, 2]
        bx, by, bzz = _body_z(sw, sx, sy, sz)
        # from_two_vectors(e_z, e_z_d)
        d = ax * bx + ay * by + az * bzz
        rw, rx, ry, rz = 1.0 + d, ay * bzz - az * by, az * bx - ax * bzz, ax * by - ay * bx
        if d < -1.0 + 1e-6:
            rw, rx, ry, rz = 0.0, 0.0, az, -ay            # a x (1, 0, 0)
            if math.sqrt(ry * ry + rz * rz) < 1e-6:
                rx, ry, rz = -az, 0.0, ax                 # a x (0, 1, 0)
        nr = math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
        if nr > 0:
            rw, rx, ry, rz = rw / nr, rx / nr, ry / nr, rz / nr
        if abs(rx) > 1 - 1e-5 or abs(ry) > 1 - 1e-5:
            rw, rx, ry, rz = sw, sx, sy, sz
        else:
            rw, rx, ry, rz = _qmul(rw, rx, ry, rz, qw, qx, qy, qz)
        mw, mx, my, mz = _qmul(rw, -rx, -ry, -rz, sw, sx, sy, sz)
        if mw < 0:
            mw, mz = -mw, -mz
        w0 = min(max(mw, -1.0), 1.0)
        w3 = min(max(mz, -1.0), 1.0)
        yw = yaw_w[i]
        dw, dx, dy, dz = _qmul(rw, rx, ry, rz, math.cos(yw * math.acos(w0)), 0.0, 0.0, math.sin(yw * math.asin(w3)))
        ew, ex, ey, ez = _qmul(qw, -qx, -qy, -qz, dw, dx, dy, dz)
        if ew < 0:
            ex, ey, ez = -ex, -ey, -ez
        # world up in body axes: rotate (0, 0, 1) by conj(q)
        ux, uy, uz = -qx, -qy, -qz
        tx, ty = 2.0 * uy, -2.0 * ux                      # t = 2 u x (0, 0, 1)
        ff = yaw_rate_ff[i]
        if ff != ff:
            ff = 0.0
        up_x = qw * tx + (uy * 0.0 - uz * ty)
        up_y = qw * ty + (uz * tx - ux * 0.0)
        up_z = 1.0 + (ux * ty - uy * tx)
        r = (2.0 * ex * gains[i, 0] + up_x * ff, 2.0 * ey * gains[i, 1] + up_y * ff,
             2.0 * ez * gains[i, 2] + up_z * ff)
        for k in range(3):
            rate_out[i, k] = min(max(r[k], -lim[i, k]), lim[i, k])


@njit(cache=True)
def rate_control(rate, rate_sp, idle, kp, ki, kd, ilim, dt, sat_pos, sat_neg, integral, rate_prev, torque_out):
    """RateControl.update (P on error, I with limit/anti-windup/i_factor, D on the measured rate);
    integrator reset and torque zero while idle (landed or disarmed)."""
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
def mixer(collective, torque, armed, t_vec, roll, pitch, yaw, b_mat, scale, torque_unit, lo, hi,
          u_out, thrust_ach, torque_ach, sat_pos, sat_neg):
    """Mixer.update: allocation, sequential desaturation (airmode off), idle/disarm, achieved
    wrench and the saturation flags for the rate controller's anti-windup."""
    sp = np.empty(4)
    w = np.empty(4)
    for i in range(collective.shape[0]):
        c = collective[i]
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


@njit(cache=True)
def inner_loop(q, bz, rates, q_sp, yaw_rate_ff, collective, armed, idle, att_gains, yaw_w, rate_lim, kp, ki, kd, ilim,
               dt, integral, rate_prev, t_vec, roll, pitch, yaw, b_mat, scale, torque_unit, lo, hi,
               rate_sp_out, torque_out, u_out, thrust_ach, torque_ach, sat_pos, sat_neg):
    """One 250 Hz tick after the estimate: attitude control -> rate control -> mixer (one call
    instead of three: the per-call overhead is most of the cost at small N)."""
    attitude_control(q, bz, q_sp, yaw_rate_ff, att_gains, yaw_w, rate_lim, rate_sp_out)
    rate_control(rates, rate_sp_out, idle, kp, ki, kd, ilim, dt, sat_pos, sat_neg, integral, rate_prev, torque_out)
    mixer(collective, torque_out, armed, t_vec, roll, pitch, yaw, b_mat, scale, torque_unit, lo, hi,
          u_out, thrust_ach, torque_ach, sat_pos, sat_neg)
