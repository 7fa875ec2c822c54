"""Cable force from the hook's load cell: f = tension * direction (ENU, the force the cable exerts
on the robot, pointing from the hook towards the payload), low-pass filtered (first order,
`cutoff_hz`, exact for irregular sample intervals: alpha = 1 - exp(-2 pi f_c dt)) to take out
load-cell noise and cable-bounce. A released cable (attached False) gives a zero force at once
and restarts the filter."""
from __future__ import annotations

import math

import numpy as np

from protocol.messages import TensionReading


class CableForceEstimator:
    def __init__(self, cutoff_hz: float = 5.0, timeout_s: float = 0.5):
        if cutoff_hz <= 0:
            raise ValueError(f"cutoff_hz must be > 0, got {cutoff_hz}")
        self.cutoff_hz = float(cutoff_hz)
        self.timeout_s = float(timeout_s)
        self.force_n: np.ndarray | None = None
        self.attached = True
        self._t_s: float | None = None

    @property
    def tension_n(self) -> float:
        """Filtered tension magnitude (N); 0 before the first reading."""
        f = self.force_n
        return 0.0 if f is None else math.sqrt(float(f @ f))

    def update(self, reading: TensionReading | None, t_s: float | None = None) -> np.ndarray | None:
        """Fold in one reading (None: keep the last value). Returns the filtered force (3,) or None
        when there has been no reading for timeout_s."""
        if reading is None:
            if self._t_s is not None and t_s is not None and t_s - self._t_s > self.timeout_s:
                return None
            return None if self.force_n is None else self.force_n.copy()
        t = float(reading.t_s)
        d = np.asarray(reading.direction_unit, dtype=float)
        dd = float(d @ d)                    # not finite when any component is NaN or inf
        if reading.attached and not (math.isfinite(reading.tension_n) and math.isfinite(dd)):
            return None if self.force_n is None else self.force_n.copy()   # corrupt reading: skip
        self.attached = bool(reading.attached)
        if not self.attached:
            self.force_n, self._t_s = np.zeros(3), t
            return self.force_n.copy()
        # Element by element in Python floats: the same roundings as the numpy expressions
        # raw = T d / |d| and f + a (raw - f), without their per-call overhead.
        tt, s = max(float(reading.tension_n), 0.0), max(math.sqrt(dd), 1e-9)
        d0, d1, d2 = d.tolist()
        raw = (tt * d0 / s, tt * d1 / s, tt * d2 / s)
        f = self.force_n
        if f is None or self._t_s is None or t - self._t_s > self.timeout_s:
            self.force_n = np.array(raw)
        elif t > self._t_s:
            a = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * (t - self._t_s))
            f0, f1, f2 = f.tolist()
            self.force_n = np.array((f0 + a * (raw[0] - f0), f1 + a * (raw[1] - f1), f2 + a * (raw[2] - f2)))
        self._t_s = t
        return self.force_n.copy()
