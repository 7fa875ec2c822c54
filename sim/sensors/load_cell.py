"""Load cell and swivel-angle sensor at the hook.

Tension: true cable tension + N(0, noise_n), clamped >= 0 (so a slack or released cable reads
small positive noise or zero). Direction: unit vector from the hook towards the cable's anchor on
the payload (top centre of the payload, the single hook the cables meet at), with isotropic
angular noise N(0, direction_noise_deg) per axis (swivel encoder), measured in the body frame and
de-rotated with the attitude estimate. Released cable: attached False, direction (0, 0, -1).
The arithmetic for all robots is `kernels.camera_and_load_cells` (with the camera), called by
the suite.
"""
from __future__ import annotations

from dataclasses import dataclass



@dataclass
class LoadCellParams:
    noise_n: float = 0.2
    direction_noise_deg: float = 1.0
