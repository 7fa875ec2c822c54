"""The agent's manoeuvres outside the outer loop, each with its own state; the phase machine
(flightstack/agent.py) decides when they run and sends what they return.

- `FlyClear`: after letting go, position setpoints on a straight ramp away from the payload
  and up; `hold()` keeps the robot at its end point.
- `HookUp`: where a joining robot waits to be hooked on: on its bearing from the payload, low
  enough that its cable reaches with 10 % to spare.
- `FallReaction`: its own vehicle sinking faster than a healthy formation ever does, for a
  while, while hooked on (motors or autopilot failed): time to open the gripper.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from flightstack.plan import RobotPlan

CLEAR_SPEED_M_S = 1.5
CLEAR_MARGIN_M = 3.0           # beyond the perception range when leaving mid-flight
FINAL_CLEAR_OUT_M = 3.0        # out from the payload after the planned (final) release
CLEAR_CLIMB_M = 2.0
CLEAR_ARRIVED_M = 0.5          # the ramp is done and the robot is this close to its end point
JOIN_REACH = 0.9               # a joining robot comes within this share of its cable length
JOIN_MAX_RADIUS = 0.7          # ... at most this share of its cable length out from the payload
FALL_DETECT_S = 0.2            # sustained descent faster than fall_release_speed_m_s -> release


@dataclass(frozen=True)
class Setpoint:
    """A position setpoint (ENU) with an optional velocity feed-forward."""
    position_m: np.ndarray
    velocity_m_s: Optional[np.ndarray] = None


def _outward(here_m: np.ndarray, centre_m: np.ndarray, bearing_rad: float) -> np.ndarray:
    """Horizontal unit vector from the centre to here (the design bearing when on top of it)."""
    out = here_m[:2] - centre_m[:2]
    norm = float(np.linalg.norm(out))
    return out / norm if norm > 1e-3 else np.array([math.cos(bearing_rad), math.sin(bearing_rad)])


class FlyClear:
    """A straight ramp at CLEAR_SPEED_M_S from `start_m` (where the robot let go) to `target_m`."""

    def __init__(self, start_m, target_m, t0_s: float, speed_m_s: float = CLEAR_SPEED_M_S):
        self.start_m = np.array(start_m, dtype=float)
        self.target_m = np.array(target_m, dtype=float)
        self.t0_s = float(t0_s)
        self._span = self.target_m - self.start_m
        self._dur_s = max(float(np.linalg.norm(self._span)) / speed_m_s, 1e-3)

    @classmethod
    def away_from(cls, plan: RobotPlan, here_m, centre_m, *, mid_flight: bool, t0_s: float) -> "FlyClear":
        """Out from the payload centre (its estimate or reference) and CLEAR_CLIMB_M up: beyond the
        others' perception range when leaving mid-flight, FINAL_CLEAR_OUT_M after the final release."""
        here = np.array(here_m, dtype=float)
        out = _outward(here, np.asarray(centre_m, dtype=float), plan.bearing_rad)
        dist = (plan.perception_range_m + CLEAR_MARGIN_M) if mid_flight else FINAL_CLEAR_OUT_M
        return cls(here, np.array([*(here[:2] + dist * out), here[2] + CLEAR_CLIMB_M]), t0_s)

    def _progress(self, now_s: float) -> float:
        return min(1.0, (now_s - self.t0_s) / self._dur_s)

    def setpoint(self, now_s: float) -> Setpoint:
        """The ramp point at now_s, with the ramp's velocity while it runs."""
        s = self._progress(now_s)
        vel = self._span / self._dur_s if s < 1.0 else np.zeros(3)
        return Setpoint(self.start_m + s * self._span, vel)

    def arrived(self, now_s: float, here_m) -> bool:
        """The ramp has ended and the robot is within CLEAR_ARRIVED_M of its end point."""
        here = np.asarray(here_m, dtype=float)
        return self._progress(now_s) >= 1.0 and float(np.linalg.norm(here - self.target_m)) < CLEAR_ARRIVED_M

    def hold(self) -> Setpoint:
        """Stay at the end point."""
        return Setpoint(self.target_m)


class HookUp:
    """Where a joining robot waits for its hook's switch: on its bearing from the payload at
    r = min(design radius, JOIN_MAX_RADIUS L), high enough above the payload hook that the cable
    spans JOIN_REACH L."""

    def __init__(self, plan: RobotPlan):
        d, length = plan.design, plan.cable_length_m
        self.bearing_rad = plan.bearing_rad
        self.radius_m = min(plan.design_radius_m, JOIN_MAX_RADIUS * length)
        self._half_height_m, self._hook_below_m = d.half_height_m, d.hook_below_m
        self._rise_m = math.sqrt(max((JOIN_REACH * length) ** 2 - self.radius_m ** 2, 0.0))   # hook to hook

    def setpoint(self, here_m, payload_m) -> Setpoint:
        """The hook-up point for the payload (estimate or reference) at `payload_m`."""
        pay = np.asarray(payload_m, dtype=float)
        out = _outward(np.asarray(here_m, dtype=float), pay, self.bearing_rad)
        z = pay[2] + self._half_height_m + self._rise_m + self._hook_below_m
        return Setpoint(np.array([*(pay[:2] + self.radius_m * out), z]))


class FallReaction:
    """Hooked on and sinking faster than `speed_m_s` (the robot's own velocity estimate) for
    FALL_DETECT_S: a healthy formation never descends that fast, so the vehicle is failing and
    should let go rather than drag the others down. speed_m_s None: never."""

    def __init__(self, speed_m_s: Optional[float], detect_s: float = FALL_DETECT_S):
        self.speed_m_s = speed_m_s
        self.detect_s = detect_s
        self._since_s: Optional[float] = None

    def triggered(self, now_s: float, vertical_velocity_m_s: float, hooked: bool) -> bool:
        """Feed one sample; True once the descent has lasted detect_s."""
        vz = float(vertical_velocity_m_s)
        if self.speed_m_s is None or not hooked or not math.isfinite(vz):
            self._since_s = None
            return False
        if vz < -self.speed_m_s:
            if self._since_s is None:
                self._since_s = now_s
            return now_s - self._since_s >= self.detect_s
        self._since_s = None
        return False
