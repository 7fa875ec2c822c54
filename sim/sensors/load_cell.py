"""Load cell and swivel-angle sensor at the hook.

Tension: true cable tension + N(0, noise_n), clamped >= 0 (so a slack or released cable reads
small positive noise or zero). Direction: unit vector from the hook towards the cable's anchor on
the payload (top centre of the payload, the single hook the cables meet at), with isotropic
angular noise N(0, direction_noise_deg) per axis (swivel encoder), measured in the body frame and
de-rotated with the attitude estimate. Released cable: attached False, direction (0, 0, -1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.sensors.kernels import noisy_directions


@dataclass
class LoadCellParams:
    noise_n: float = 0.2
    direction_noise_deg: float = 1.0


def read_load_cells(hook_pos_m: np.ndarray, anchor_pos_m: np.ndarray, tension_n: np.ndarray,
                    attached: np.ndarray, derot: np.ndarray, p: LoadCellParams, rng: np.random.Generator):
    """Vectorised over N robots: (tension_n (N,), direction_unit (N, 3), attached (N,))."""
    n = len(hook_pos_m)
    rel = np.ascontiguousarray(anchor_pos_m - hook_pos_m, dtype=float)
    noise_t = p.noise_n * rng.standard_normal(n)
    noise_a = math.radians(p.direction_noise_deg) * rng.standard_normal((n, 2))
    att = np.asarray(attached, dtype=bool)
    t = np.maximum(np.where(att, tension_n, 0.0) + noise_t, 0.0)
    _, _, d = noisy_directions(rel, noise_a, np.ascontiguousarray(derot, dtype=float), 1e-9)
    d[~att] = (0.0, 0.0, -1.0)
    return t, d, att
