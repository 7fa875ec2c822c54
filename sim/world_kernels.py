"""Fused per-step kernels of the World (numba): rotations, drag, rotors + cables + force
assembly, the state snapshot, and the autopilot-tick combination of those.

One compiled call replaces ~40 small numpy calls per physics step (their ~1 us dispatch each
dominated the world's cost at 1-10 robots). Plain loops, no fastmath: IEEE results, same on
every run. tests/test_world.py checks them against the straightforward numpy formulation."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def rotations_kernel(S, R):
    """Rotation matrices R (M, 3, 3) from the quaternions (x, y, z, w) in state rows S[:, 3:7]."""
    for b in range(S.shape[0]):
        x, y, z, w = S[b, 3], S[b, 4], S[b, 5], S[b, 6]
        R[b, 0, 0] = x * x - y * y - z * z + w * w
        R[b, 0, 1] = 2.0 * (x * y - z * w)
        R[b, 0, 2] = 2.0 * (x * z + y * w)
        R[b, 1, 0] = 2.0 * (x * y + z * w)
        R[b, 1, 1] = -x * x + y * y - z * z + w * w
        R[b, 1, 2] = 2.0 * (y * z - x * w)
        R[b, 2, 0] = 2.0 * (x * z - y * w)
        R[b, 2, 1] = 2.0 * (y * z + x * w)
        R[b, 2, 2] = -x * x - y * y + z * z + w * w


@njit(cache=True)
def drag_kernel(S, R, wind, w, scale_over_wmax2, half_rho_cda, rotor_drag, out_body):
    """Body-frame drag (M, 3) of all bodies (row M-1: payload) against the local wind: quadratic
    body drag plus linear rotor drag (robots, scaled by the sum of rotor thrust fractions)."""
    n = S.shape[0] - 1
    for b in range(n + 1):
        ax, ay, az = S[b, 7] - wind[b, 0], S[b, 8] - wind[b, 1], S[b, 9] - wind[b, 2]
        vx = R[b, 0, 0] * ax + R[b, 1, 0] * ay + R[b, 2, 0] * az        # R^T v_air
        vy = R[b, 0, 1] * ax + R[b, 1, 1] * ay + R[b, 2, 1] * az
        vz = R[b, 0, 2] * ax + R[b, 1, 2] * ay + R[b, 2, 2] * az
        speed = np.sqrt(vx * vx + vy * vy + vz * vz)
        lin = 0.0
        if b < n:
            s = 0.0
            for j in range(4):
                s += w[b, j] * w[b, j]
            lin = rotor_drag * s * scale_over_wmax2[b]
        out_body[b, 0] = -vx * (half_rho_cda[b, 0] * speed + lin)
        out_body[b, 1] = -vy * (half_rho_cda[b, 1] * speed + lin)
        out_body[b, 2] = -vz * (half_rho_cda[b, 2] * speed)


@njit(cache=True)
def forces_kernel(S, R, wv, alpha, W, rp, drag_b, hook_r, anchor_local, cab, breaking_n, snap, ft):
    """One physics step of everything explicit: rotation matrices, motor lag, rotor wrench,
    tension-only cables, and the world-frame force ft[:, 0] and torque ft[:, 1] per body: rotor +
    drag (body frame, rotated) + cable at the hook; the payload (last row) gets drag minus every
    cable force and anchor x (-f). Packed arguments (few arguments: dispatch costs ~0.1 us each):
    wv (2, N, 4) = rotor speeds (updated) and commanded speeds; rp (3, N) = thrust scale, weight
    of a held robot, held flag; cab (6, N) = CableSet._buf (k, c/dt, length, previous distance,
    tension, stretch; last three updated). Returns the number of cables that just snapped
    (tension > breaking_n; their tension is 0, `snap` marks them)."""
    w, w_cmd = wv[0], wv[1]
    scale, held_fz, held = rp[0], rp[1], rp[2]
    k_att, c_att_dt, length, dist_prev, tension, stretch = cab[0], cab[1], cab[2], cab[3], cab[4], cab[5]
    force, torque = ft[:, 0], ft[:, 1]
    n = S.shape[0] - 1
    rotations_kernel(S, R)
    fpx = fpy = fpz = tpx = tpy = tpz = 0.0
    nsnap = 0
    px, py, pz = S[n, 0], S[n, 1], S[n, 2]
    for i in range(n):
        bx = by = bz = tx = ty = tz = 0.0
        for j in range(4):                             # motor lag, then (w^2 @ W) * scale
            wj = w[i, j] + (w_cmd[i, j] - w[i, j]) * alpha
            w[i, j] = wj
            w2 = wj * wj
            bx += w2 * W[j, 0]
            by += w2 * W[j, 1]
            bz += w2 * W[j, 2]
            tx += w2 * W[j, 3]
            ty += w2 * W[j, 4]
            tz += w2 * W[j, 5]
        sc = scale[i]
        bx, by, bz = bx * sc + drag_b[i, 0], by * sc + drag_b[i, 1], bz * sc + drag_b[i, 2]
        tx, ty, tz = tx * sc, ty * sc, tz * sc
        r = R[i]
        hx = r[0, 0] * hook_r[0] + r[0, 1] * hook_r[1] + r[0, 2] * hook_r[2]   # hook offset, world
        hy = r[1, 0] * hook_r[0] + r[1, 1] * hook_r[1] + r[1, 2] * hook_r[2]
        hz = r[2, 0] * hook_r[0] + r[2, 1] * hook_r[1] + r[2, 2] * hook_r[2]
        al = anchor_local[i]
        ax = R[n, 0, 0] * al[0] + R[n, 0, 1] * al[1] + R[n, 0, 2] * al[2]      # anchor offset, world
        ay = R[n, 1, 0] * al[0] + R[n, 1, 1] * al[1] + R[n, 1, 2] * al[2]
        az = R[n, 2, 0] * al[0] + R[n, 2, 1] * al[1] + R[n, 2, 2] * al[2]
        dx, dy, dz = px + ax - (S[i, 0] + hx), py + ay - (S[i, 1] + hy), pz + az - (S[i, 2] + hz)
        dist = np.sqrt(dx * dx + dy * dy + dz * dz)
        e = dist - length[i]
        t = k_att[i] * e + c_att_dt[i] * (dist - dist_prev[i])
        if not (e > 0.0) or not (t > 0.0):             # slack, or the damper would push: no force
            t = 0.0
        snap[i] = t > breaking_n
        if snap[i]:
            t = 0.0
            nsnap += 1
        dist_prev[i] = dist
        stretch[i] = e
        tension[i] = t
        s = t / max(dist, 1e-9)
        fx, fy, fz = s * dx, s * dy, s * dz
        fpx -= fx
        fpy -= fy
        fpz -= fz
        tpx -= ay * fz - az * fy
        tpy -= az * fx - ax * fz
        tpz -= ax * fy - ay * fx
        if held[i] != 0.0:                             # kinematic robot: only its weight is cancelled
            force[i, 0] = force[i, 1] = 0.0
            force[i, 2] = held_fz[i]
            torque[i, 0] = torque[i, 1] = torque[i, 2] = 0.0
            continue
        force[i, 0] = r[0, 0] * bx + r[0, 1] * by + r[0, 2] * bz + fx
        force[i, 1] = r[1, 0] * bx + r[1, 1] * by + r[1, 2] * bz + fy
        force[i, 2] = r[2, 0] * bx + r[2, 1] * by + r[2, 2] * bz + fz
        torque[i, 0] = r[0, 0] * tx + r[0, 1] * ty + r[0, 2] * tz + hy * fz - hz * fy
        torque[i, 1] = r[1, 0] * tx + r[1, 1] * ty + r[1, 2] * tz + hz * fx - hx * fz
        torque[i, 2] = r[2, 0] * tx + r[2, 1] * ty + r[2, 2] * tz + hx * fy - hy * fx
    r = R[n]
    bx, by, bz = drag_b[n, 0], drag_b[n, 1], drag_b[n, 2]
    force[n, 0] = r[0, 0] * bx + r[0, 1] * by + r[0, 2] * bz + fpx
    force[n, 1] = r[1, 0] * bx + r[1, 1] * by + r[1, 2] * bz + fpy
    force[n, 2] = r[2, 0] * bx + r[2, 1] * by + r[2, 2] * bz + fpz
    torque[n, 0], torque[n, 1], torque[n, 2] = tpx, tpy, tpz
    return nsnap


@njit(cache=True)
def state_kernel(S, R, S_prev, hook_r, inv_dt, wind, w, v3, v4, pl):
    """Snapshot fields for WorldState: v3 (6, N, 3) = pos, vel, body rates (R^T omega),
    acceleration (velocity difference / dt), hook position, wind; v4 (2, N, 4) = quaternion,
    rotor speeds; pl (10,) = payload pos, vel, quaternion. R must match S."""
    n = S.shape[0] - 1
    for i in range(n):
        r = R[i]
        for c in range(3):
            v3[0, i, c] = S[i, c]
            v3[1, i, c] = S[i, 7 + c]
            v3[2, i, c] = r[0, c] * S[i, 10] + r[1, c] * S[i, 11] + r[2, c] * S[i, 12]
            v3[3, i, c] = (S[i, 7 + c] - S_prev[i, 7 + c]) * inv_dt
            v3[4, i, c] = S[i, c] + r[c, 0] * hook_r[0] + r[c, 1] * hook_r[1] + r[c, 2] * hook_r[2]
            v3[5, i, c] = wind[i, c]
        for c in range(4):
            v4[0, i, c] = S[i, 3 + c]
            v4[1, i, c] = w[i, c]
    for c in range(10):
        pl[c] = S[n, c]


@njit(cache=True)
def tick_kernel(S, R, S_prev, hook_r, inv_dt, wind, w, scale_over_wmax2, half_rho_cda, rotor_drag, drag_b,
                v3, v4, pl):
    """Autopilot tick in one call: rotations, drag (drag_kernel) and the snapshot (state_kernel)."""
    rotations_kernel(S, R)
    drag_kernel(S, R, wind, w, scale_over_wmax2, half_rho_cda, rotor_drag, drag_b)
    state_kernel(S, R, S_prev, hook_r, inv_dt, wind, w, v3, v4, pl)
