"""Camera-like payload detector (downward fisheye, 210 deg FOV, object detector + size-based depth).

The camera sits at the robot centre looking down (body -z). The payload is detected when its
centre is no more than 15 deg above the camera's horizon (210 deg FOV = 180 + 2 x 15, in the
body frame, so a tilted robot tilts its horizon), closer than `max_range_m` (the detection box
gets too small beyond) and farther than `min_range_m`, and the frame is not missed (probability
`miss_rate`). A detection reports
- the unit bearing to the payload centre with isotropic angular noise N(0, bearing_noise_deg)
  per tangent axis (bounding-box centre through the fisheye model), and
- the size-based distance d (1 + frac * N(0, 1)) (polynomial fit of distance vs box diagonal:
  error proportional to distance),
both de-rotated to the local-level frame with the autopilot's attitude estimate. The arithmetic
for all robots is `kernels.camera_and_load_cells` (with the load cells), called by the suite.
"""
from __future__ import annotations

from dataclasses import dataclass



@dataclass
class CameraParams:
    bearing_noise_deg: float = 1.0
    distance_noise_frac: float = 0.05
    miss_rate: float = 0.05
    fov_deg: float = 210.0
    max_range_m: float = 25.0
    min_range_m: float = 0.2
