"""Simulated robot sensors: LiDAR-like neighbour sensor (geometric or raycast), camera-like payload
detector, hook load cell. `SensorSuite` (suite.py) batches all robots and emits one
`protocol.messages.SensorFrame` per robot."""
from sim.sensors.suite import SensorSuite

__all__ = ["SensorSuite"]
