"""Payload tracking from the fisheye camera (and optionally the hook's cable direction).

Camera measurement: z = own position + bearing_unit * distance (local-level frame = ENU axes),
with an anisotropic covariance: sigma along the bearing = distance_frac * d (size-based depth),
across it = d * bearing_sigma (box-centre bearing):
    R = s_par^2 b b^T + s_perp^2 (I - b b^T).
A constant-velocity Kalman filter [x, y, z, vx, vy, vz] smooths it (filterpy's equations; backend
"compiled" (default) runs a frame's predict and camera update in one call, `kernels.payload_step`,
"stepwise" the same steps from Python with `kernels.cv_gated_update` (bit-identical, a test
checks), "filterpy" in a filterpy.kalman.KalmanFilter - a test checks they agree to 1e-9); missed
frames (detected False or no message) only predict (coast). Measurements failing a chi-square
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
from filterpy.kalman import KalmanFilter

from protocol.messages import PayloadDetection, TensionReading
from flightstack.perception.kernels import (PAYLOAD_ACCEPTED, PAYLOAD_NONE, PAYLOAD_REINIT, PAYLOAD_REJECTED,
                                           camera_measurement, cv_gated_update, cv_predict, payload_step)
from flightstack.perception.neighbours import cv_model

_H = np.hstack([np.eye(3), np.zeros((3, 3))])
_I6 = np.eye(6)
_DOWN = np.array([0.0, 0.0, -1.0])


class PayloadTracker:
    """Filtered absolute payload position and velocity (ENU), or None when lost."""

    def __init__(self, *, bearing_sigma_deg: float = 1.0, distance_frac: float = 0.05,
                 min_sigma_m: float = 0.02, accel_var: float = 4.0, timeout_s: float = 1.0,
                 gate_chi2: float = 16.27, reinit_after_rejects: int = 3, init_speed_sigma_m_s: float = 1.0,
                 cable_length_m: float | None = None, cable_sigma_m: float = 0.1,
                 taut_tension_n: float = 2.0, hook_offset_m=(0.0, 0.0, -0.12), anchor_to_centre_m: float = 0.1,
                 backend: str = "compiled"):
        if backend not in ("compiled", "stepwise", "filterpy"):
            raise ValueError(f"backend must be 'compiled', 'stepwise' or 'filterpy', got {backend!r}")
        self.backend = backend
        self.bearing_sigma_rad = math.radians(bearing_sigma_deg)
        self.distance_frac = float(distance_frac)
        self.min_sigma_m = float(min_sigma_m)
        self.accel_var = float(accel_var)
        self.timeout_s = float(timeout_s)
        self.gate_chi2 = float(gate_chi2)
        self.reinit_after_rejects = int(reinit_after_rejects)
        self._rejects_in_row = 0
        self.reinits = 0
        self.init_speed_sigma_m_s = float(init_speed_sigma_m_s)
        self.cable_length_m = cable_length_m
        self.cable_sigma_m = float(cable_sigma_m)
        self.taut_tension_n = float(taut_tension_n)
        self.hook_offset_m = np.asarray(hook_offset_m, dtype=float)
        self.anchor_to_centre_m = float(anchor_to_centre_m)
        self.x: np.ndarray | None = None          # filter state (6,) and covariance (6, 6); None: no track
        self.P: np.ndarray | None = None
        self._kf = KalmanFilter(dim_x=6, dim_z=3) if backend == "filterpy" else None
        if self._kf is not None:
            self._kf.H = _H
        self._cable_r = np.eye(3) * self.cable_sigma_m ** 2
        self._anchor_drop_m = np.array([0.0, 0.0, self.anchor_to_centre_m])
        self._t_s: float | None = None
        self._last_camera_t_s = -math.inf
        self.rejected = 0
        self._xb, self._pb = np.zeros((1, 6)), np.zeros((1, 6, 6))    # "compiled": x, P are their rows
        self._cfg_key = self._cfg_vec = None          # payload_step's parameters: see _cfg

    def _cfg(self) -> np.ndarray:
        """payload_step's parameter vector, rebuilt when one changes (they are public, and the
        stepwise path reads them live)."""
        key = (self.distance_frac, self.bearing_sigma_rad, self.min_sigma_m, self.timeout_s, self.gate_chi2,
               self.reinit_after_rejects, self.init_speed_sigma_m_s)
        if key != self._cfg_key:
            self._cfg_key = key
            self._cfg_vec = np.array(key[:5] + (float(self.reinit_after_rejects), self.init_speed_sigma_m_s ** 2))
        return self._cfg_vec

    def camera_measurement(self, det: PayloadDetection, own_position_m) -> tuple[np.ndarray, np.ndarray]:
        """(z (3,), R (3, 3)) absolute payload position measurement from one detection."""
        return camera_measurement(np.asarray(own_position_m, dtype=float), np.asarray(det.bearing_unit, dtype=float),
                                  float(det.distance_m), self.distance_frac, self.bearing_sigma_rad, self.min_sigma_m)

    def _predict(self, t_s: float) -> None:
        if self.x is not None and self._t_s is not None and t_s > self._t_s:
            f, q = cv_model(t_s - self._t_s, self.accel_var)
            if self._kf is not None:
                self._kf.x, self._kf.P = self.x, self.P
                self._kf.predict(F=f, Q=q)
                self.x, self.P = self._kf.x, self._kf.P
            else:
                cv_predict(self.x[None], self.P[None], f, q)
        if self._t_s is None or t_s > self._t_s:
            self._t_s = t_s

    def _init(self, z: np.ndarray, r: np.ndarray) -> None:
        self.x = np.concatenate([z, np.zeros(3)])
        self.P = np.zeros((6, 6))
        self.P[:3, :3] = r
        self.P[3:, 3:] = np.eye(3) * self.init_speed_sigma_m_s ** 2

    def _gated_update(self, z: np.ndarray, r: np.ndarray) -> bool:
        if self._kf is None:
            ok = cv_gated_update(self.x, self.P, z, np.ascontiguousarray(r), self.gate_chi2)
        else:
            y = z - self.x[:3]
            ok = not float(y @ np.linalg.solve(self.P[:3, :3] + r, y)) > self.gate_chi2
            if ok:
                self._kf.x, self._kf.P = self.x.copy(), self.P.copy()
                self._kf.update(z, R=r)
                self.x, self.P = self._kf.x, self._kf.P
        if not ok:
            self.rejected += 1
        return ok

    @staticmethod
    def _valid_detection(det: PayloadDetection) -> bool:
        """Finite positive distance and a finite bearing of norm > 0.5 (else a corrupt message)."""
        d = float(det.distance_m)
        if not (math.isfinite(d) and d > 0):
            return False
        b = np.asarray(det.bearing_unit, dtype=float)
        bb = float(b @ b)
        return math.isfinite(bb) and bb > 0.25

    def _camera_compiled(self, det: PayloadDetection | None, own: np.ndarray, t: float) -> None:
        """Predict and the camera detection in one compiled call (`kernels.payload_step`): the
        same steps and numbers as the stepwise path in update()."""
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
        ev = payload_step(self._xb, self._pb, self.x is not None, predict, f, q, own, detected, b,
                          float(det.distance_m) if detected else math.nan, self._t_s, self._last_camera_t_s,
                          self._rejects_in_row, self._cfg())
        if ev == PAYLOAD_NONE:
            return
        if ev == PAYLOAD_REJECTED:
            self.rejected += 1
            self._rejects_in_row += 1
            return
        self.x, self.P = self._xb[0], self._pb[0]
        self._last_camera_t_s = self._t_s
        if ev == PAYLOAD_ACCEPTED:
            self._rejects_in_row = 0
        elif ev == PAYLOAD_REINIT:
            self.rejected += 1
            self._rejects_in_row = 0
            self.reinits += 1

    def update(self, det: PayloadDetection | None, own_position_m, t_s: float,
               tension: TensionReading | None = None):
        """Process this cycle's detection (None or detected False: coast). Returns (pos, vel) or (None, None)."""
        own = np.asarray(own_position_m, dtype=float)
        if self.backend == "compiled":
            self._camera_compiled(det, own, float(t_s))
            if self.cable_length_m is None:
                return self.estimate()
            own_ok = math.isfinite(float(own.sum()))
        else:
            self._predict(float(t_s))
            own_ok = math.isfinite(float(own.sum()))        # NaN or inf anywhere -> not finite
        if self.backend != "compiled" and own_ok and det is not None and det.detected and self._valid_detection(det):
            z, r = self.camera_measurement(det, own)
            if self.x is None or self._t_s - self._last_camera_t_s > self.timeout_s:
                self._init(z, r)
                self._last_camera_t_s = self._t_s
            elif self._gated_update(z, r):
                self._last_camera_t_s = self._t_s
                self._rejects_in_row = 0
            else:
                self._rejects_in_row += 1
                if self._rejects_in_row >= self.reinit_after_rejects:
                    self._init(z, r)
                    self._last_camera_t_s = self._t_s
                    self._rejects_in_row = 0
                    self.reinits += 1
        if (own_ok and self.cable_length_m is not None and self.x is not None and tension is not None
                and np.isfinite(tension.direction_unit).all()
                and tension.attached and tension.tension_n >= self.taut_tension_n and not self.lost):
            z = (own + self.hook_offset_m
                 + np.asarray(tension.direction_unit, dtype=float) * self.cable_length_m
                 - self._anchor_drop_m)
            self._gated_update(z, self._cable_r)
        return self.estimate()

    @property
    def lost(self) -> bool:
        return self.x is None or self._t_s is None or self._t_s - self._last_camera_t_s > self.timeout_s

    def estimate(self):
        """(position (3,), velocity (3,)) absolute ENU, or (None, None) after the timeout."""
        if self.lost:
            return None, None
        return self.x[:3].copy(), self.x[3:].copy()
