"""Sensor messages a robot's stack consumes (on a real robot the LiDAR, camera and load-cell
drivers publish these; in simulation `sim.sensors` does). One SensorFrame per sensor cycle.

Axes: every vector is expressed in the robot's *local-level* frame: origin at the sensor
(robot centre), axes parallel to the mission's ENU frame (the driver de-rotates with the
autopilot's attitude, as a real driver does with its IMU). Units are in the field names.
Wire format (UDP, `swarmlift sitl` sensor ports): one JSON object per datagram, see
`SensorFrame.to_json` / `SensorFrame.from_json`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Optional

import numpy as np


@dataclass
class LidarScan:
    """Points returned by nearby objects (robots' reflective tape) within range and FOV."""
    t_s: float
    points_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (k, 3)
    range_m: float = 8.0


@dataclass
class PayloadDetection:
    """Camera detection of the payload: unit bearing and size-based distance.
    `detected` False means the frame was missed (no box)."""
    t_s: float
    detected: bool
    bearing_unit: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    distance_m: float = float("nan")


@dataclass
class TensionReading:
    """Load cell at the hook: cable tension magnitude (N) and the cable's unit direction from
    the hook towards the payload (from the hook's swivel angle sensor)."""
    t_s: float
    tension_n: float
    direction_unit: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    attached: bool = True


@dataclass
class SensorFrame:
    t_s: float
    lidar: Optional[LidarScan] = None
    payload: Optional[PayloadDetection] = None
    tension: Optional[TensionReading] = None

    def to_json(self) -> bytes:
        d = {"t_s": self.t_s}
        if self.lidar is not None:
            d["lidar"] = {"t_s": self.lidar.t_s, "range_m": self.lidar.range_m,
                          "points_m": np.round(self.lidar.points_m, 4).tolist()}
        if self.payload is not None:
            d["payload"] = {"t_s": self.payload.t_s, "detected": self.payload.detected,
                            "bearing_unit": list(map(float, self.payload.bearing_unit)),
                            "distance_m": None if not np.isfinite(self.payload.distance_m) else float(self.payload.distance_m)}
        if self.tension is not None:
            d["tension"] = {"t_s": self.tension.t_s, "tension_n": float(self.tension.tension_n),
                            "direction_unit": list(map(float, self.tension.direction_unit)),
                            "attached": bool(self.tension.attached)}
        return json.dumps(d, separators=(",", ":")).encode()

    @classmethod
    def from_json(cls, data: bytes) -> "SensorFrame":
        """Parse a datagram; raises ValueError on anything malformed (callers drop the frame)."""
        try:
            d = json.loads(data)
            f = cls(t_s=float(d["t_s"]))
            if "lidar" in d:
                pts = np.asarray(d["lidar"]["points_m"], dtype=float).reshape(-1, 3)
                f.lidar = LidarScan(float(d["lidar"]["t_s"]), pts, float(d["lidar"].get("range_m", 8.0)))
            if "payload" in d:
                p = d["payload"]
                dist = p.get("distance_m")
                f.payload = PayloadDetection(float(p["t_s"]), bool(p["detected"]),
                                             np.asarray(p["bearing_unit"], dtype=float).reshape(3),
                                             float("nan") if dist is None else float(dist))
            if "tension" in d:
                q = d["tension"]
                f.tension = TensionReading(float(q["t_s"]), float(q["tension_n"]),
                                           np.asarray(q["direction_unit"], dtype=float).reshape(3),
                                           bool(q.get("attached", True)))
            return f
        except (KeyError, TypeError, ValueError, json.JSONDecodeError) as err:
            raise ValueError(f"malformed sensor frame: {err}") from None
