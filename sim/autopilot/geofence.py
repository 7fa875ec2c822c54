"""One vehicle's geofence as PX4's navigator keeps it (geofence.cpp): inclusion and exclusion
polygons and circles in the local ENU frame (metres from home), plus GF_MAX_HOR_DIST /
GF_MAX_VER_DIST. Inside = (no inclusion area, or inside at least one) and outside every
exclusion area; like PX4 the fence is two-dimensional (its altitude is ignored) and only the
vertical limit looks at height. The breach action (GF_ACTION) is the navigator's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class FencePolygon:
    """A polygon area: vertices (east, north) in metres from home, in order, at least 3."""
    vertices_m: tuple[tuple[float, float], ...]
    inclusion: bool

    def contains(self, x: float, y: float) -> bool:
        """Even-odd ray casting (points on an edge count either way)."""
        inside = False
        v = self.vertices_m
        j = len(v) - 1
        for i in range(len(v)):
            (xi, yi), (xj, yj) = v[i], v[j]
            if (yi > y) != (yj > y) and x < (xj - xi) * (y - yi) / (yj - yi) + xi:
                inside = not inside
            j = i
        return inside


@dataclass(frozen=True)
class FenceCircle:
    center_m: tuple[float, float]
    radius_m: float
    inclusion: bool

    def contains(self, x: float, y: float) -> bool:
        return math.hypot(x - self.center_m[0], y - self.center_m[1]) <= self.radius_m


@dataclass(frozen=True)
class Geofence:
    """The uploaded fence areas (empty: none)."""
    areas: tuple[FencePolygon | FenceCircle, ...] = ()

    def inside(self, x: float, y: float) -> bool:
        """PX4's rule: inside an inclusion area (if there is one) and outside all exclusions."""
        inclusions = [a for a in self.areas if a.inclusion]
        if inclusions and not any(a.contains(x, y) for a in inclusions):
            return False
        return not any(a.contains(x, y) for a in self.areas if not a.inclusion)


def breach(fence: Geofence, x: float, y: float, z: float, max_hor_m: float, max_ver_m: float) -> str | None:
    """Why (x, y, z) (ENU from home) violates the fence, None if it does not."""
    if max_hor_m > 0.0 and math.hypot(x, y) > max_hor_m:
        return "Maximum distance from home reached"
    if max_ver_m > 0.0 and z > max_ver_m:
        return "Maximum altitude reached"
    if fence.areas and not fence.inside(x, y):
        return "Geofence violated"
    return None
