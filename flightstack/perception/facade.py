"""Perception facade: one object per robot combining neighbour tracking, payload tracking and the
cable-force estimate. The agent calls it once per sensor frame (or per control step with
frame=None to coast) with its own position/velocity from the autopilot link:

    perception = Perception.for_robot(mission, robot)          # robot number k, 1-based
    out = perception.update(frame, own_position_m, own_velocity_m_s)    # frame: SensorFrame | None
    obs = out.observation(own_position_m, own_velocity_m_s)    # -> flightstack.control.types.Observation

With frame=None pass t_s (the agent's clock, same time base as the frames' t_s).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from flightstack.control.types import Neighbour, Observation, copy_neighbours
from protocol.constants import REFLECTOR_RADIUS_M
from protocol.messages import SensorFrame
from flightstack.perception.neighbours import NeighbourTracker
from flightstack.perception.payload import PayloadTracker
from flightstack.perception.tension import CableForceEstimator

# Mean depth of the returns in front of the robot centre: (2/3) R for the geometric sensor's
# spherical reflector; about 0.2 m for raycast hits on the 0.46 m collision box (0.23 face-on,
# 0.16 corner-on).
CENTROID_OFFSET_M = {"geometric": 2.0 / 3.0 * REFLECTOR_RADIUS_M, "raycast": 0.2}


@dataclass
class PerceptionOutput:
    t_s: float
    neighbours: list[Neighbour] = field(default_factory=list)
    payload_position_m: Optional[np.ndarray] = None
    payload_velocity_m_s: Optional[np.ndarray] = None
    cable_force_n: Optional[np.ndarray] = None    # force the cable exerts on the robot, ENU, points to payload
    tension_n: float = 0.0                        # filtered tension magnitude
    attached: bool = True

    def observation(self, position_m, velocity_m_s) -> Observation:
        """The controller's Observation from this output and the robot's own state estimate."""
        return Observation(self.t_s, np.asarray(position_m, dtype=float), np.asarray(velocity_m_s, dtype=float),
                           copy_neighbours(self.neighbours), self.payload_position_m, self.payload_velocity_m_s,
                           self.cable_force_n, self.attached)        # positional: Observation's field order


class Perception:
    """Neighbours (LiDAR), payload (camera, optionally cable geometry) and cable force (load cell)."""

    def __init__(self, range_m: float, *, neighbours: NeighbourTracker | None = None,
                 payload: PayloadTracker | None = None, cable: CableForceEstimator | None = None):
        self.neighbours = neighbours or NeighbourTracker(range_m)
        self.payload = payload or PayloadTracker()
        self.cable = cable or CableForceEstimator()
        self.last = PerceptionOutput(t_s=0.0)

    @classmethod
    def for_robot(cls, mission, robot: int, *, use_cable_geometry: bool = False) -> "Perception":
        """Tuned from the mission: perception range, sensor noise figures and LiDAR mode. With
        use_cable_geometry the payload tracker also uses the configured cable length (biased when
        the true length differs: off by default, as in the paper)."""
        s = mission.sensors
        r = mission.robot(robot)
        rng_m = r.perception_range_m or s.lidar_range_m
        nt = NeighbourTracker(rng_m, centroid_offset_m=CENTROID_OFFSET_M[s.mode])
        pay = mission.payload
        half_h = pay.radius_m if pay.shape == "sphere" else pay.size_m[2] / 2
        pt = PayloadTracker(bearing_sigma_deg=max(s.camera_noise_bearing_deg, 0.1),
                            distance_frac=max(s.camera_noise_distance_frac, 0.005),
                            cable_length_m=r.cable_length_m if use_cable_geometry else None,
                            anchor_to_centre_m=half_h)
        return cls(rng_m, neighbours=nt, payload=pt)

    def update(self, frame: SensorFrame | None, own_position_m, own_velocity_m_s=None,
               t_s: float | None = None) -> PerceptionOutput:
        """Fold in one frame (None, or a frame missing a sensor: those parts coast to t_s).
        own_velocity_m_s is accepted for the interface and not used yet (no scan motion compensation)."""
        if frame is not None:
            t, lidar, det, ten = float(frame.t_s), frame.lidar, frame.payload, frame.tension
        else:
            t, lidar, det, ten = float(t_s if t_s is not None else self.last.t_s), None, None, None
        own = np.asarray(own_position_m, dtype=float)
        cable = self.cable
        nbrs = self.neighbours.update(lidar, own, t)
        p, v = self.payload.update(det, own, t, ten)
        f = cable.update(ten, t)
        self.last = out = PerceptionOutput(t, nbrs, p, v, f, cable.tension_n, cable.attached)   # field order
        return out
