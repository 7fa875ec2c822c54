"""LiDAR-like neighbour sensor (MID360-like: 360 deg horizontal, -7..+53 deg vertical FOV).

Only returns from the robots' reflective tape are kept (a real driver thresholds on intensity),
so the ground, the payload and the platforms never appear in a scan. Two modes, same output:

- geometric: the in-range robot pairs from one compiled search (`kernels.visible_pairs`: per
  robot the candidates along the swarm's widest axis; cost ~ N log N + candidates, not N^2);
  each visible neighbour returns `points_per_target` points on its reflector, a sphere of radius
  REFLECTOR_RADIUS_M, uniformly spread over its projected disc as a scan would hit it (so the
  points lie on the half facing the sensor). Occlusion is ignored.
- raycast: PyBullet rayTestBatch from each sensor over an azimuth x elevation scan pattern that
  shifts every frame (like the MID360's non-repetitive pattern); a hit on another robot's body is a
  return. Occlusion is real. Only the pattern's rays that pass near a robot in range are cast
  (same result as the full pattern). For small swarms.

Both: target visible iff sensor-to-target distance is within [min_range_m, range_i] and its
elevation in the sensor's (body) frame is within the FOV; range noise N(0, noise_m) along the
beam; a whole target is dropped with probability `dropout` per scan (tape edge-on, missed
sweep). Output points are relative to the sensor, in the local-level frame the driver gets by
de-rotating with the autopilot's attitude estimate (so attitude error becomes sensor error).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from protocol.constants import REFLECTOR_RADIUS_M
from sim.sensors.kernels import reflector_points
from sim.sensors.kernels import visible_pairs as _visible_pairs

GOLDEN = 0.6180339887498949
MAX_RAYS_PER_BATCH = 16384  # pybullet's limit per rayTestBatch call


@dataclass
class LidarParams:
    fov_deg: tuple[float, float] = (-7.0, 53.0)
    noise_m: float = 0.03
    dropout: float = 0.05
    points_per_target: int = 6
    reflector_radius_m: float = REFLECTOR_RADIUS_M
    min_range_m: float = 0.1
    ray_az_step_deg: float = 2.0
    ray_el_step_deg: float = 4.0


def _split_by_owner(owner: np.ndarray, pts: np.ndarray, n: int) -> list[np.ndarray]:
    """Group rows of pts (already sorted by owner) into n arrays."""
    counts = np.bincount(owner, minlength=n)
    return np.split(pts, np.cumsum(counts)[:-1])


def visible_pairs(pos_m: np.ndarray, body_z: np.ndarray, range_m: np.ndarray, p: LidarParams):
    """Directed (src, dst) pairs of robots with dst in src's range and vertical FOV, sorted by
    (src, dst), with rel = pos[dst] - pos[src] and the distance (`kernels.visible_pairs`)."""
    lo, hi = (math.sin(math.radians(a)) for a in p.fov_deg)
    return _visible_pairs(np.ascontiguousarray(pos_m, dtype=float), np.ascontiguousarray(body_z, dtype=float),
                          np.ascontiguousarray(range_m, dtype=float), float(p.min_range_m), lo, hi)


def geometric_scan(pos_m, body_z, derot, range_m, p: LidarParams, rng: np.random.Generator) -> list[np.ndarray]:
    """Per robot (k, 3) points relative to the sensor, local-level frame (see module docstring).
    derot (N, 3, 3) = R_est R_true^T maps true ENU vectors to what the driver reports."""
    n = len(pos_m)
    src, dst, rel, d = visible_pairs(pos_m, body_z, range_m, p)
    keep = rng.random(src.size) >= p.dropout
    src, rel, d = src[keep], rel[keep], d[keep]
    k = p.points_per_target
    if src.size == 0:
        return [np.zeros((0, 3)) for _ in range(n)]
    u = rng.random(2 * src.size * k)        # = random((P, k)) twice: the same numbers, one call
    u_rho, u_phi = u[:src.size * k].reshape(src.size, k), u[src.size * k:].reshape(src.size, k)
    g_noise = rng.standard_normal((src.size, k))
    pts = reflector_points(rel, d, src, np.ascontiguousarray(derot), float(p.reflector_radius_m), float(p.noise_m),
                           u_rho, u_phi, g_noise)
    counts = np.bincount(src, minlength=n) * k
    ends = np.cumsum(counts).tolist()
    flat = pts.reshape(-1, 3)
    return [flat[e - c:e] for e, c in zip(ends, counts.tolist())]


def scan_pattern(p: LidarParams, frame: int) -> np.ndarray:
    """Unit ray directions (R, 3) in the sensor (body) frame; the grid shifts by golden-ratio
    fractions of a step every frame so the pattern covers the FOV densely over time."""
    off_az = (frame * GOLDEN) % 1.0
    off_el = (frame * GOLDEN * GOLDEN) % 1.0
    az = np.radians((np.arange(0.0, 360.0, p.ray_az_step_deg) + off_az * p.ray_az_step_deg))
    lo, hi = p.fov_deg
    el = np.radians(np.arange(lo + off_el * p.ray_el_step_deg, hi, p.ray_el_step_deg))
    a, e = np.meshgrid(az, el)
    a, e = a.ravel(), e.ravel()
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=1)


def raycast_scan(client_id: int, body_ids, pos_m, rot_true, derot, range_m, p: LidarParams,
                 rng: np.random.Generator, frame: int, bound_radius_m: float = 0.45) -> list[np.ndarray]:
    """Per robot (k, 3) points from PyBullet rays (see module docstring). Only rays that pass
    within `bound_radius_m` of some robot in range are cast (the others can only hit ground,
    payload or platforms, whose returns the driver discards anyway), so the result equals the
    full scan at a few per cent of the rays."""
    import pybullet

    n = len(pos_m)
    dirs_b = scan_pattern(p, frame)
    m = len(dirs_b)
    dirs_w = np.einsum("nij,rj->nri", rot_true, dirs_b)                    # (N, R, 3)
    pairs = cKDTree(pos_m).query_pairs(float(range_m.max()) + bound_radius_m, output_type="ndarray")
    src = np.concatenate([pairs[:, 0], pairs[:, 1]]) if len(pairs) else np.zeros(0, dtype=np.int64)
    dst = np.concatenate([pairs[:, 1], pairs[:, 0]]) if len(pairs) else np.zeros(0, dtype=np.int64)
    rel = pos_m[dst] - pos_m[src]
    d = np.linalg.norm(rel, axis=1)
    ok = d <= range_m[src] + bound_radius_m
    src, rel, d = src[ok], rel[ok], d[ok]
    cos_thr = np.cos(np.arcsin(np.clip(bound_radius_m / np.maximum(d, 1e-9), 0.0, 1.0)))
    wanted = np.zeros((n, m), dtype=bool)
    for a in range(0, len(src), 256):     # chunks bound the (pairs x rays) temporary
        s_, u_ = src[a:a + 256], rel[a:a + 256] / d[a:a + 256, None]
        hit_cone = np.einsum("prj,pj->pr", dirs_w[s_], u_) >= cos_thr[a:a + 256, None]
        np.logical_or.at(wanted, s_, hit_cone)
    own_idx, ray_idx = np.nonzero(wanted)
    if own_idx.size == 0:
        return [np.zeros((0, 3)) for _ in range(n)]
    dw = dirs_w[own_idx, ray_idx]
    start = pos_m[own_idx] + p.min_range_m * dw
    end = pos_m[own_idx] + range_m[own_idx, None] * dw
    hits = []
    for a in range(0, len(start), MAX_RAYS_PER_BATCH):
        hits.extend(pybullet.rayTestBatch(start[a:a + MAX_RAYS_PER_BATCH].tolist(),
                                          end[a:a + MAX_RAYS_PER_BATCH].tolist(),
                                          physicsClientId=client_id))
    body_index = {int(b): j for j, b in enumerate(body_ids)}
    hit_body = np.array([body_index.get(h[0], -1) for h in hits], dtype=np.int64)
    keep_hit = (hit_body >= 0) & (hit_body != own_idx)
    if not keep_hit.any():
        return [np.zeros((0, 3)) for _ in range(n)]
    sel = np.flatnonzero(keep_hit)
    hit_pos = np.array([hits[j][3] for j in sel])
    own, tgt = own_idx[sel], hit_body[sel]
    # Dropout per (sensor, target) pair, drawn in a fixed order.
    uniq, inv = np.unique(own * n + tgt, return_inverse=True)
    keep = (rng.random(uniq.size) >= p.dropout)[inv.reshape(-1)]
    rel = hit_pos - pos_m[own]
    r = np.linalg.norm(rel, axis=1)
    rel *= (1.0 + p.noise_m * rng.standard_normal(r.size) / r)[:, None]
    rel = np.einsum("pij,pj->pi", derot[own], rel)
    own, rel = own[keep], rel[keep]
    return _split_by_owner(own, rel, n)
