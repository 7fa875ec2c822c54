"""Compiled (numba) loops of the simulated sensors. The random draws stay with the caller (numpy
Generator, same order), so a seed gives the same streams; these only do the per-point arithmetic
that otherwise costs a dozen small numpy temporaries per scan."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def reflector_points(rel, d, src, derot, radius_m, noise_m, u_rho, u_phi, g_noise):
    """Returns on each visible neighbour's spherical reflector, as lidar.geometric_scan describes:
    for pair p (sensor src[p], offset rel[p] at distance d[p]) and return j, a point uniform over
    the reflector's projected disc, radius rho = R sqrt(u_rho), angle 2 pi u_phi, on the sphere's
    near side (depth sqrt(R^2 - rho^2) towards the sensor); range noise noise_m g_noise along the
    beam; then de-rotated with derot[src[p]]. Returns (P, k, 3)."""
    n_p, k = u_rho.shape
    out = np.empty((n_p, k, 3))
    for p in range(n_p):
        u0, u1, u2 = rel[p, 0] / d[p], rel[p, 1] / d[p], rel[p, 2] / d[p]
        if abs(u2) >= 0.9:                      # e1 = u x x_hat near the z axis, else u x z_hat
            a0, a1, a2 = 0.0, u2, -u1
        else:
            a0, a1, a2 = u1, -u0, 0.0
        na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        a0, a1, a2 = a0 / na, a1 / na, a2 / na
        b0 = u1 * a2 - u2 * a1                  # e2 = u x e1
        b1 = u2 * a0 - u0 * a2
        b2 = u0 * a1 - u1 * a0
        m = derot[src[p]]
        for j in range(k):
            rho = radius_m * math.sqrt(u_rho[p, j])
            phi = 2.0 * math.pi * u_phi[p, j]
            depth = math.sqrt(max(radius_m * radius_m - rho * rho, 0.0))
            c, s = rho * math.cos(phi), rho * math.sin(phi)
            q0 = rel[p, 0] + c * a0 + s * b0 - depth * u0
            q1 = rel[p, 1] + c * a1 + s * b1 - depth * u1
            q2 = rel[p, 2] + c * a2 + s * b2 - depth * u2
            f = 1.0 + noise_m * g_noise[p, j] / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
            q0, q1, q2 = q0 * f, q1 * f, q2 * f
            for i in range(3):
                out[p, j, i] = m[i, 0] * q0 + m[i, 1] * q1 + m[i, 2] * q2
    return out


@njit(cache=True)
def _perp(u0, u1, u2):
    """Two unit vectors perpendicular to unit u and to each other: u x z_hat, or u x x_hat near the z axis."""
    if abs(u2) >= 0.9:
        a0, a1, a2 = 0.0, u2, -u1
    else:
        a0, a1, a2 = u1, -u0, 0.0
    na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    a0, a1, a2 = a0 / na, a1 / na, a2 / na
    return a0, a1, a2, u1 * a2 - u2 * a1, u2 * a0 - u0 * a2, u0 * a1 - u1 * a0


@njit(cache=True)
def noisy_directions(rel, noise_rad, derot, min_norm):
    """Unit vectors along rel (N, 3) (norm floored at min_norm) tilted by noise_rad (N, 2) along
    the two perpendicular axes, renormalised, de-rotated with derot (N, 3, 3).
    Returns (unit (N, 3) before the noise, distance (N,), noisy de-rotated unit (N, 3))."""
    n = rel.shape[0]
    u = np.empty((n, 3))
    dist = np.empty(n)
    out = np.empty((n, 3))
    for i in range(n):
        d = math.sqrt(rel[i, 0] * rel[i, 0] + rel[i, 1] * rel[i, 1] + rel[i, 2] * rel[i, 2])
        dist[i] = d
        dm = max(d, min_norm)
        u0, u1, u2 = rel[i, 0] / dm, rel[i, 1] / dm, rel[i, 2] / dm
        u[i, 0], u[i, 1], u[i, 2] = u0, u1, u2
        a0, a1, a2, b0, b1, b2 = _perp(u0, u1, u2)
        q0 = u0 + noise_rad[i, 0] * a0 + noise_rad[i, 1] * b0
        q1 = u1 + noise_rad[i, 0] * a1 + noise_rad[i, 1] * b1
        q2 = u2 + noise_rad[i, 0] * a2 + noise_rad[i, 1] * b2
        nq = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
        q0, q1, q2 = q0 / nq, q1 / nq, q2 / nq
        m = derot[i]
        for k in range(3):
            out[i, k] = m[k, 0] * q0 + m[k, 1] * q1 + m[k, 2] * q2
    return u, dist, out


ALL_CANDIDATES_MAX = 32       # visible_pairs: up to this many robots every robot is a candidate


@njit(cache=True)
def _visible(pos, body_z, range_m, min_range_m, sin_lo, sin_hi, s, t):
    """(dst t within src s's [min_range_m, range_m[s]] and its body-frame elevation sine within
    [sin_lo, sin_hi], rel = pos[t] - pos[s] (3 floats), distance)."""
    r0, r1, r2 = pos[t, 0] - pos[s, 0], pos[t, 1] - pos[s, 1], pos[t, 2] - pos[s, 2]
    dd = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    sin_el = (r0 * body_z[s, 0] + r1 * body_z[s, 1] + r2 * body_z[s, 2]) / max(dd, 1e-9)
    ok = dd <= range_m[s] and dd >= min_range_m and sin_el >= sin_lo and sin_el <= sin_hi
    return ok, r0, r1, r2, dd


@njit(cache=True)
def visible_pairs(pos, body_z, range_m, min_range_m, sin_lo, sin_hi):
    """Directed pairs (src, dst) of robots with dst visible from src (`_visible`), sorted by
    (src, dst). Returns (src, dst, rel (k, 3) = pos[dst] - pos[src], d (k,)). Candidates per
    source: the robots within the largest range along the swarm's widest axis (sorted once,
    binary-searched per source), so the cost follows the neighbour count, not N^2; up to
    ALL_CANDIDATES_MAX robots simply all of them (cheaper than the sort and searches)."""
    n = pos.shape[0]
    every = n <= ALL_CANDIDATES_MAX
    axis, spread = 0, -1.0
    for a in range(3):
        lo, hi = np.inf, -np.inf
        for i in range(n):
            lo, hi = min(lo, pos[i, a]), max(hi, pos[i, a])
        if hi - lo > spread:
            axis, spread = a, hi - lo
    r_max = range_m.max() * (1.0 + 1e-9) + 1e-9 if n else 0.0    # a superset: rounding never cuts a pair
    order = np.arange(n) if every else np.argsort(pos[:, axis], kind="mergesort")
    coord = pos[order, axis]
    seen = np.empty(n, dtype=np.int64)
    cap = 8 * n + 16
    src = np.empty(cap, dtype=np.int64)
    dst = np.empty(cap, dtype=np.int64)
    rel = np.empty((cap, 3))
    d = np.empty(cap)
    k = 0
    for s in range(n):
        lo, hi = 0, n
        if not every:
            lo = np.searchsorted(coord, pos[s, axis] - r_max, side="left")
            hi = np.searchsorted(coord, pos[s, axis] + r_max, side="right")
        m = 0
        for c in range(lo, hi):
            t = order[c]
            if t != s and _visible(pos, body_z, range_m, min_range_m, sin_lo, sin_hi, s, t)[0]:
                seen[m] = t
                m += 1
        if k + m > cap:
            cap = 2 * (k + m)
            src2, dst2, rel2, d2 = (np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64),
                                    np.empty((cap, 3)), np.empty(cap))
            src2[:k], dst2[:k], rel2[:k], d2[:k] = src[:k], dst[:k], rel[:k], d[:k]
            src, dst, rel, d = src2, dst2, rel2, d2
        for t in seen[:m] if every else np.sort(seen[:m]):     # candidates in index order when every
            _, r0, r1, r2, dd = _visible(pos, body_z, range_m, min_range_m, sin_lo, sin_hi, s, t)
            src[k], dst[k] = s, t
            rel[k, 0], rel[k, 1], rel[k, 2] = r0, r1, r2
            d[k] = dd
            k += 1
    return src[:k], dst[:k], rel[:k], d[:k]


@njit(cache=True)
def _quat_matrix(x, y, z, w, out):
    """Rotation matrix of quaternion (x, y, z, w), normalised here, into out (3, 3)."""
    nq = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / nq, y / nq, z / nq, w / nq
    xx, yy, zz, ww = x * x, y * y, z * z, w * w
    out[0, 0] = xx - yy - zz + ww
    out[1, 0] = 2 * (x * y + z * w)
    out[2, 0] = 2 * (x * z - y * w)
    out[0, 1] = 2 * (x * y - z * w)
    out[1, 1] = -xx + yy - zz + ww
    out[2, 1] = 2 * (y * z + x * w)
    out[0, 2] = 2 * (x * z + y * w)
    out[1, 2] = 2 * (y * z - x * w)
    out[2, 2] = -xx - yy + zz + ww


@njit(cache=True)
def derotation(q_true_xyzw, q_est_wxyz):
    """(R_true (N, 3, 3), derot = R_est R_true^T (N, 3, 3)) from the true attitudes and the
    autopilot's estimates; an estimate that is not finite or has norm < 1e-6 counts as perfect."""
    n = q_true_xyzw.shape[0]
    r_true = np.empty((n, 3, 3))
    derot = np.empty((n, 3, 3))
    r_est = np.empty((3, 3))
    for i in range(n):
        _quat_matrix(q_true_xyzw[i, 0], q_true_xyzw[i, 1], q_true_xyzw[i, 2], q_true_xyzw[i, 3], r_true[i])
        w, x, y, z = q_est_wxyz[i, 0], q_est_wxyz[i, 1], q_est_wxyz[i, 2], q_est_wxyz[i, 3]
        s = w * w + x * x + y * y + z * z
        if not math.isfinite(s) or math.sqrt(s) < 1e-6:
            x, y, z, w = q_true_xyzw[i, 0], q_true_xyzw[i, 1], q_true_xyzw[i, 2], q_true_xyzw[i, 3]
        _quat_matrix(x, y, z, w, r_est)
        for a in range(3):
            for b in range(3):
                derot[i, a, b] = r_est[a, 0] * r_true[i, b, 0] + r_est[a, 1] * r_true[i, b, 1] \
                    + r_est[a, 2] * r_true[i, b, 2]
    return r_true, derot


@njit(cache=True)
def camera_and_load_cells(pay_rel, cam_noise_rad, dist_noise, miss, body_z, horizon, min_range_m, max_range_m,
                          derot, hook_rel, dir_noise_rad, tension_noise_n, tension_n, attached):
    """Every robot's camera detection and load-cell reading after the random draws (models:
    camera.py, load_cell.py). Camera: noisy de-rotated bearing to the payload (pay_rel (N, 3)), detected when in view
    (bearing . body z <= horizon), not missed, within [min, max] range; distance d (1 + noise)
    (factor floored at 0.05), NaN when not detected. Load cell: tension + noise clamped >= 0
    (0 + noise when released), noisy de-rotated direction to the anchor (hook_rel (N, 3)),
    (0, 0, -1) when released. Returns (detected, bearing (N, 3), distance, tension, direction (N, 3))."""
    n = pay_rel.shape[0]
    u, d, bearing = noisy_directions(pay_rel, cam_noise_rad, derot, 1e-9)
    detected = np.empty(n, dtype=np.bool_)
    dist = np.empty(n)
    ten = np.empty(n)
    for i in range(n):
        up = u[i, 0] * body_z[i, 0] + u[i, 1] * body_z[i, 1] + u[i, 2] * body_z[i, 2]
        detected[i] = up <= horizon and not miss[i] and d[i] <= max_range_m and d[i] >= min_range_m
        dist[i] = d[i] * max(1.0 + dist_noise[i], 0.05) if detected[i] else np.nan
        v = (tension_n[i] if attached[i] else 0.0) + tension_noise_n[i]
        ten[i] = v if (v >= 0.0 or v != v) else 0.0
    _, _, direction = noisy_directions(hook_rel, dir_noise_rad, derot, 1e-9)
    for i in range(n):
        if not attached[i]:
            direction[i, 0], direction[i, 1], direction[i, 2] = 0.0, 0.0, -1.0
    return detected, bearing, dist, ten, direction
