"""Airframe parameters (from urdf/<airframe>.yaml) as a typed dataclass."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from mission.airframes import AIRFRAME_DIR
from mission.loader import read_yaml

URDF_DIR = AIRFRAME_DIR          # the one catalogue (mission.airframes checks names at load time)


@dataclass(frozen=True)
class Airframe:
    name: str
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    arm_length_m: float
    k_f: float
    k_m: float
    motor_time_constant_s: float
    max_rotor_speed_rad_s: float
    min_rotor_speed_rad_s: float
    rotor_drag_coefficient: float
    body_drag_area_m2: tuple[float, float, float]
    cable_attach_offset_m: tuple[float, float, float]
    collision_radius_m: float

    @property
    def max_thrust_n(self) -> float:
        """Total static thrust at full throttle (4 rotors)."""
        return 4.0 * self.k_f * self.max_rotor_speed_rad_s ** 2

    @property
    def urdf_path(self) -> Path:
        return URDF_DIR / f"{self.name}.urdf"

    def rotor_positions_m(self) -> np.ndarray:
        """Rotor positions in FLU body axes, X configuration, PX4 motor order
        (1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW)."""
        a = self.arm_length_m / np.sqrt(2.0)
        return np.array([[a, -a, 0.0], [-a, a, 0.0], [a, a, 0.0], [-a, -a, 0.0]])

    def rotor_spin_dirs(self) -> np.ndarray:
        """+1 for CCW seen from above (reaction yaw torque is -k_m w^2 * dir... see sim.rotors)."""
        return np.array([1.0, 1.0, -1.0, -1.0])


@lru_cache(maxsize=None)
def load_airframe(name: str = "quadrotor") -> Airframe:
    path = URDF_DIR / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in URDF_DIR.glob("*.yaml"))
        raise ValueError(f"unknown airframe {name!r}: no {path.name} in urdf/ (have {known})")
    d = read_yaml(path, ValueError, what="airframe")
    fields = {f for f in Airframe.__dataclass_fields__ if f != "name"}
    if not isinstance(d, dict) or set(d) != fields:
        got = set(d) if isinstance(d, dict) else set()
        raise ValueError(f"{path.name}: missing {sorted(fields - got)}, unknown {sorted(got - fields)}")
    af = Airframe(name=name, **{k: (tuple(float(x) for x in v) if isinstance(v, list) else float(v))
                                for k, v in d.items()})
    if min(af.mass_kg, af.k_f, af.k_m, af.motor_time_constant_s, af.max_rotor_speed_rad_s, af.arm_length_m,
           *af.inertia_kg_m2) <= 0:
        raise ValueError(f"{path.name}: masses, inertias, rotor coefficients and speeds must be > 0")
    return af
