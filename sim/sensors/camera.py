"""Camera-like payload detector (downward fisheye, 210 deg FOV, object detector + size-based depth).

The camera sits at the robot centre looking down (body -z). The payload is detected when its
centre is no more than 15 deg above the camera's horizon (210 deg FOV = 180 + 2 x 15, in the
body frame, so a tilted robot tilts its horizon), closer than `max_range_m` (the detection box
gets too small beyond) and farther than `min_range_m`, and the frame is not missed (probability
`miss_rate`). A detection reports
- the unit bearing to the payload centre with isotropic angular noise N(0, bearing_noise_deg)
  per tangent axis (bounding-box centre through the fisheye model), and
- the size-based distance d (1 + frac * N(0, 1)) (polynomial fit of distance vs box diagonal:
  error proportional to distance),
both de-rotated to the local-level frame with the autopilot's attitude estimate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.sensors.kernels import noisy_directions


@dataclass
class CameraParams:
    bearing_noise_deg: float = 1.0
    distance_noise_frac: float = 0.05
    miss_rate: float = 0.05
    fov_deg: float = 210.0
    max_range_m: float = 25.0
    min_range_m: float = 0.2


def detect_payload(pos_m: np.ndarray, body_z: np.ndarray, derot: np.ndarray, payload_pos_m: np.ndarray,
                   p: CameraParams, rng: np.random.Generator):
    """Vectorised over N robots. Returns (detected (N,) bool, bearing_unit (N, 3), distance_m (N,))
    in the local-level frame; NaN distance where not detected."""
    n = len(pos_m)
    rel = np.ascontiguousarray(payload_pos_m[None, :] - pos_m, dtype=float)
    horizon = math.sin(math.radians(0.5 * p.fov_deg - 90.0))
    miss = rng.random(n) < p.miss_rate
    nb = math.radians(p.bearing_noise_deg) * rng.standard_normal((n, 2))
    nd = p.distance_noise_frac * rng.standard_normal(n)
    u, d, b = noisy_directions(rel, nb, np.ascontiguousarray(derot, dtype=float), 1e-9)
    in_view = np.einsum("ij,ij->i", u, body_z) <= horizon
    detected = in_view & ~miss & (d <= p.max_range_m) & (d >= p.min_range_m)
    dist = np.where(detected, d * np.maximum(1.0 + nd, 0.05), np.nan)
    return detected, b, dist
