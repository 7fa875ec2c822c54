"""Payload tracking from the fisheye camera (and optionally the hook's cable direction).

Camera measurement: z = own position + bearing_unit * distance (local-level frame = ENU axes),
with an anisotropic covariance: sigma along the bearing = distance_frac * d (size-based depth),
across it = d * bearing_sigma (box-centre bearing):
    R = s_par^2 b b^T + s_perp^2 (I - b b^T).
A constant-velocity Kalman filter [x, y, z, vx, vy, vz] smooths it (a frame's predict and camera
update are one compiled call, `kernels.payload_step`); missed frames (detected False or no
message) only predict (coast). Measurements failing a chi-square
gate (3 dof, `gate_chi2`) are dropped as false detections - but `reinit_after_rejects` rejections
in a row mean the filter, not the camera, is wrong (the payload manoeuvred harder than the model
allows), so it re-initialises on the latest detection. With no accepted camera measurement for
`timeout_s` the tracker reports None and re-initialises on the next detection.

Optional second measurement (off unless `cable_length_m` is given): while the load cell reads
the cable taut (tension >= taut_tension_n), the payload centre is at
    own position + hook_offset_m + direction_unit * cable_length_m - (0, 0, anchor_to_centre_m),
with isotropic sigma `cable_sigma_m` (swivel-angle noise times length, cable stretch, payload
tilt). It is biased if the true cable length differs from the configured one, which is why the
paper's method (and Perception.for_robot by default) relies on the camera alone.
"""
from __future__ import annotations

import math

import numpy as np

from protocol.messages import PayloadDetection, TensionReading
from flightstack.perception.kernels import (PAYLOAD_ACCEPTED, PAYLOAD_NONE, PAYLOAD_REINIT, PAYLOAD_REJECTED,
                                           PAYLOAD_PARAMS, cv_gated_update, cv_model, pack_record, payload_step)

_I6 = np.eye(6)
_DOWN = np.array([0.0, 0.0, -1.0])


class PayloadTracker:
    """Filtered absolute payload position and velocity (ENU), or None when lost. The tuning
    attributes may be changed between updates."""

    def __init__(self, *, bearing_sigma_deg: float = 1.0, distance_frac: float = 0.05,
                 min_sigma_m: float = 0.02, accel_var: float = 4.0, timeout_s: float = 1.0,
                 gate_chi2: float = 16.27, reinit_after_rejects: int = 3, init_speed_sigma_m_s: float = 1.0,
                 cable_length_m: float | None = None, cable_sigma_m: float = 0.1,
                 taut_tension_n: float = 2.0, hook_offset_m=(0.0, 0.0, -0.12), anchor_to_centre_m: float = 0.1):
        self.bearing_sigma_rad = math.radians(bearing_sigma_deg)
        self.distance_frac = float(distance_frac)
        self.min_sigma_m = float(min_sigma_m)
        self.accel_var = float(accel_var)
        self.timeout_s = float(timeout_s)
        self.gate_chi2 = float(gate_chi2)
        self.reinit_after_rejects = int(reinit_after_rejects)
        self.init_speed_sigma_m_s = float(init_speed_sigma_m_s)
        self.cable_length_m = cable_length_m
        self.cable_sigma_m = float(cable_sigma_m)
        self.taut_tension_n = float(taut_tension_n)
        self.hook_offset_m = np.asarray(hook_offset_m, dtype=float)
        self.anchor_to_centre_m = float(anchor_to_centre_m)
        self.rejected = 0                         # gate rejections (camera and cable), total
        self.reinits = 0                          # re-initialisations after rejects in a row
        self.x: np.ndarray | None = None          # filter state (6,) and covariance (6, 6); None: no track
        self.P: np.ndarray | None = None
        self._x, self._p = np.zeros(6), np.zeros((6, 6))      # the filter's buffers (x, P are them once tracking)
        self._cable_r = np.eye(3) * self.cable_sigma_m ** 2
        self._anchor_drop_m = np.array([0.0, 0.0, self.anchor_to_centre_m])
        self._t_s: float | None = None
        self._last_camera_t_s = -math.inf
        self._rejects_in_row = 0
        self._params_key: tuple | None = None
        self._params: np.ndarray | None = None    # one PAYLOAD_PARAMS record

    def _payload_params(self) -> np.ndarray:
        """payload_step's parameters, re-packed when a tuning attribute changed."""
        key = (self.distance_frac, self.bearing_sigma_rad, self.min_sigma_m, self.timeout_s, self.gate_chi2,
               self.reinit_after_rejects, self.init_speed_sigma_m_s)
        if key != self._params_key:
            self._params_key = key
            self._params = pack_record(
                PAYLOAD_PARAMS, distance_frac=float(self.distance_frac), bearing_sigma_rad=float(self.bearing_sigma_rad),
                min_sigma_m=float(self.min_sigma_m), timeout_s=float(self.timeout_s), gate_chi2=float(self.gate_chi2),
                reinit_after_rejects=int(self.reinit_after_rejects), init_vel_var=float(self.init_speed_sigma_m_s ** 2))
        return self._params

    def _camera(self, det: PayloadDetection | None, own: np.ndarray, t: float) -> None:
        """Predict to t and fold in the camera detection (one `kernels.payload_step` call)."""
        predict, f, q = False, _I6, _I6
        if self.x is not None and self._t_s is not None and t > self._t_s:
            f, q = cv_model(t - self._t_s, self.accel_var)
            predict = True
        if self._t_s is None or t > self._t_s:
            self._t_s = t
        detected = det is not None and bool(det.detected)
        b = _DOWN if not detected else det.bearing_unit
        if type(b) is not np.ndarray or b.dtype != np.float64:
            b = np.asarray(b, dtype=float)
        ev = payload_step(self._x, self._p, self.x is not None, predict, f, q, own, detected, b,
                          float(det.distance_m) if detected else math.nan, self._t_s, self._last_camera_t_s,
                          self._rejects_in_row, self._payload_params())
        if ev == PAYLOAD_NONE:
            return
        if ev == PAYLOAD_REJECTED:
            self.rejected += 1
            self._rejects_in_row += 1
            return
        self.x, self.P = self._x, self._p
        self._last_camera_t_s = self._t_s
        if ev == PAYLOAD_ACCEPTED:
            self._rejects_in_row = 0
        elif ev == PAYLOAD_REINIT:
            self.rejected += 1
            self._rejects_in_row = 0
            self.reinits += 1

    def _cable(self, tension: TensionReading, own: np.ndarray) -> None:
        """The cable-geometry measurement, gated, while the cable is taut and the track is live."""
        if not (math.isfinite(float(own.sum())) and self.x is not None and np.isfinite(tension.direction_unit).all()
                and tension.attached and tension.tension_n >= self.taut_tension_n and not self.lost):
            return
        z = (own + self.hook_offset_m + np.asarray(tension.direction_unit, dtype=float) * self.cable_length_m
             - self._anchor_drop_m)
        if not cv_gated_update(self.x, self.P, z, self._cable_r, self.gate_chi2):
            self.rejected += 1

    def update(self, det: PayloadDetection | None, own_position_m, t_s: float,
               tension: TensionReading | None = None):
        """Process this cycle's detection (None or detected False: coast) and, with cable_length_m,
        the load cell's reading. Returns (pos, vel) or (None, None)."""
        own = np.asarray(own_position_m, dtype=float)
        self._camera(det, own, float(t_s))
        if self.cable_length_m is not None and tension is not None:
            self._cable(tension, own)
        return self.estimate()

    @property
    def lost(self) -> bool:
        return self.x is None or self._t_s is None or self._t_s - self._last_camera_t_s > self.timeout_s

    def estimate(self):
        """(position (3,), velocity (3,)) absolute ENU, or (None, None) after the timeout."""
        if self.lost:
            return None, None
        return self.x[:3].copy(), self.x[3:].copy()
