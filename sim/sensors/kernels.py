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
