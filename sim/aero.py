"""Aerodynamic drag of robots and payload against the local wind (batched, body axes).

For every body b with body-frame airspeed v = R_b^T (v_b - wind(p_b)):
- quadratic body drag   F_q = -1/2 rho (CdA ⊙ v) |v|        (CdA per body axis, m^2)
- linear rotor drag     F_r = -c_r * s * (v_x, v_y, 0)        (robots only; s = sum of rotor thrust
  fractions T_i / T_max_rotor; the in-plane "H-force" of loaded rotors, linear in airspeed)
The payload uses the quadratic form with CdA = C_d * (face area normal to each body axis).
"""
from __future__ import annotations

import math

import numpy as np

from mission.schema import Payload
from sim.airframe import Airframe

AIR_DENSITY_KG_M3 = 1.225  # ISA sea level
_XY = np.array([1.0, 1.0, 0.0])


def payload_cda_m2(payload: Payload) -> np.ndarray:
    """(3,) C_d * projected area normal to each payload body axis."""
    if payload.shape == "sphere":
        a = math.pi * payload.radius_m ** 2
        return payload.drag_coefficient * np.array([a, a, a])
    sx, sy, sz = payload.size_m
    return payload.drag_coefficient * np.array([sy * sz, sx * sz, sx * sy])


class DragModel:
    """Drag coefficients of N robots + 1 payload, stacked (row N is the payload)."""

    def __init__(self, airframe: Airframe, n: int, payload: Payload, rho_kg_m3: float = AIR_DENSITY_KG_M3):
        cda = np.empty((n + 1, 3))
        cda[:n] = np.asarray(airframe.body_drag_area_m2, dtype=float)
        cda[n] = payload_cda_m2(payload)
        self.half_rho_cda = 0.5 * rho_kg_m3 * cda
        self.rotor_drag_coefficient = float(airframe.rotor_drag_coefficient)
        self.n = n
        self._lin = np.zeros((n + 1, 1))

    def body_force(self, v_air_body: np.ndarray, thrust_fraction_sum: np.ndarray) -> np.ndarray:
        """Body-frame drag (N+1, 3) from body-frame airspeed (N+1, 3) and the robots' (N,)
        sum of rotor thrust fractions."""
        speed = np.sqrt(np.add.reduce(v_air_body * v_air_body, 1))[:, None]
        lin = self._lin
        lin[: self.n, 0] = self.rotor_drag_coefficient * thrust_fraction_sum
        return -v_air_body * (self.half_rho_cda * speed + lin * _XY)
