"""Local perception: neighbour tracking from LiDAR returns, payload tracking from camera
detections, cable tension from the hook's load cell. Entry point: `Perception` (facade.py);
see docs/PERCEPTION.md."""
from flightstack.perception.facade import Perception, PerceptionOutput

__all__ = ["Perception", "PerceptionOutput"]
