"""Where a released robot may set down: on the landing surfaces it is told of in the shared
mission (the ground and the top faces of `world.platforms`), never the simulator's.

A platform's edge is a hazard from both sides: a robot landing on the top face near the edge
tips over it, one landing on the ground next to the footprint touches the wall. So a landing
point is safe when it is at least `margin_m` from every footprint's boundary (inside or
outside); `landing_point` keeps a safe point as it is and otherwise moves it to the nearest
safe point. The margin (`landing_margin_m`) is the robot's prop-tip half-width, three sigma of
its GNSS error and how far from the point the robot may touch down (the clear manoeuvre's
arrival tolerance and the autopilot's drift in LAND).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mission.schema import Mission

SAFE_TOL_M = 1e-9        # a point pushed exactly to the margin counts as safe


@dataclass(frozen=True)
class Footprint:
    """A platform's footprint in the horizontal plane (ENU, m) and the height of its top face."""
    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float
    top_m: float = 0.0

    def crossed_by(self, a_xy, b_xy, pad_m: float) -> bool:
        """Whether the segment a-b passes over this footprint grown by pad_m on every side
        (Liang-Barsky clipping of the segment against the box)."""
        (ax, ay), (bx, by) = (float(a_xy[0]), float(a_xy[1])), (float(b_xy[0]), float(b_xy[1]))
        lo, hi = 0.0, 1.0
        for p0, d, mn, mx in ((ax, bx - ax, self.x_min_m - pad_m, self.x_max_m + pad_m),
                              (ay, by - ay, self.y_min_m - pad_m, self.y_max_m + pad_m)):
            if abs(d) < 1e-12:
                if not mn <= p0 <= mx:
                    return False
                continue
            t0, t1 = sorted(((mn - p0) / d, (mx - p0) / d))
            lo, hi = max(lo, t0), min(hi, t1)
            if lo > hi:
                return False
        return True

    def boundary_distance_m(self, x: float, y: float) -> float:
        """Distance from (x, y) to the footprint's edge (from inside or outside)."""
        if self.x_min_m <= x <= self.x_max_m and self.y_min_m <= y <= self.y_max_m:
            return min(x - self.x_min_m, self.x_max_m - x, y - self.y_min_m, self.y_max_m - y)
        dx = max(self.x_min_m - x, 0.0, x - self.x_max_m)
        dy = max(self.y_min_m - y, 0.0, y - self.y_max_m)
        return math.hypot(dx, dy)

    def candidates(self, x: float, y: float, margin_m: float) -> list[tuple[float, float]]:
        """Points near (x, y) that are margin_m from this footprint's edge: the nearest one on
        the top face (if the face is wider than 2 margin_m) and the nearest ones on the ground."""
        m = margin_m
        out = []
        if self.x_max_m - self.x_min_m >= 2 * m and self.y_max_m - self.y_min_m >= 2 * m:
            out.append((min(max(x, self.x_min_m + m), self.x_max_m - m), min(max(y, self.y_min_m + m), self.y_max_m - m)))
        out += [(self.x_min_m - m, y), (self.x_max_m + m, y), (x, self.y_min_m - m), (x, self.y_max_m + m)]
        cx = self.x_min_m if x < self.x_min_m else (self.x_max_m if x > self.x_max_m else None)
        cy = self.y_min_m if y < self.y_min_m else (self.y_max_m if y > self.y_max_m else None)
        if cx is not None and cy is not None:              # beside a corner: out along the corner's ray
            d = math.hypot(x - cx, y - cy)
            if d > 0.0:
                out.append((cx + m * (x - cx) / d, cy + m * (y - cy) / d))
        return out


@dataclass(frozen=True)
class LandingSurfaces:
    """The platform footprints of a mission and the margin a landing point keeps from their edges."""
    footprints: tuple[Footprint, ...]
    margin_m: float

    @classmethod
    def from_mission(cls, mission: Mission, margin_m: float) -> LandingSurfaces:
        """From the mission's `world.platforms` (what every robot is told)."""
        prints = []
        for p in mission.world.platforms:
            (cx, cy), (sx, sy, sz) = p.center_xy_m, p.size_m
            prints.append(Footprint(cx - sx / 2, cx + sx / 2, cy - sy / 2, cy + sy / 2, float(sz)))
        return cls(tuple(prints), float(margin_m))

    def clearance_m(self, xy) -> float:
        """Distance from xy to the nearest footprint edge (inf without platforms)."""
        x, y = float(xy[0]), float(xy[1])
        return min((f.boundary_distance_m(x, y) for f in self.footprints), default=math.inf)

    def highest_top_m(self, a_xy, b_xy, pad_m: float) -> float:
        """The highest top face under the straight path a-b, footprints grown by pad_m (0: the
        ground only)."""
        return max((f.top_m for f in self.footprints if f.crossed_by(a_xy, b_xy, pad_m)), default=0.0)

    def is_safe(self, xy) -> bool:
        return self.clearance_m(xy) >= self.margin_m - SAFE_TOL_M

    def landing_point(self, xy) -> np.ndarray:
        """xy itself when it is safe, else the nearest safe point among each footprint's
        candidates; when none is safe (platforms too close together for the margin) the
        candidate with the largest clearance."""
        xy = np.asarray(xy, dtype=float)
        if self.is_safe(xy):
            return xy
        x, y = float(xy[0]), float(xy[1])
        cands = [c for f in self.footprints for c in f.candidates(x, y, self.margin_m)]
        safe = [c for c in cands if self.is_safe(c)]
        if safe:
            best = min(safe, key=lambda c: math.hypot(c[0] - x, c[1] - y))
        else:
            best = max(cands, key=self.clearance_m)
        return np.array(best, dtype=float)


def landing_margin_m(mission: Mission, touchdown_offset_m: float) -> float:
    """The robot's half-width (controller.vehicle_half_width_m), 3 sigma of its GNSS noise
    (sensors.gnss_noise_m) and how far from the landing point it may touch down."""
    return float(mission.controller.vehicle_half_width_m + 3.0 * mission.sensors.gnss_noise_m + touchdown_offset_m)
