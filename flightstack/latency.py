"""Own state predicted across the autopilot link's delay (a Smith predictor).

The outer loop flies acceleration setpoints on the vehicle's own position and velocity, both of
which cross the MAVLink link: on a radio with latency the state the stack reads is old and its
setpoint acts late. The loop was designed with one control period between a setpoint and its
effect (the lockstep pipe's round trip); `horizon_s(rtt)` is the round trip beyond that, and
`predict` carries the received state over it with the acceleration setpoints sent in that time
(they are what the vehicle has flown since the state was sampled and until the next setpoint
acts). No excess round trip (a perfect link): the state passes unchanged.
"""
from __future__ import annotations

from collections import deque

import numpy as np

MIN_EXCESS_PERIODS = 0.5        # round trips within half a control period of the designed one are not compensated
MAX_HORIZON_S = 1.0             # beyond this the prediction is worse than the delay


class DelayPredictor:
    def __init__(self, control_period_s: float):
        self.period_s = float(control_period_s)
        self._sent: deque[tuple[float, np.ndarray]] = deque(maxlen=int(MAX_HORIZON_S / self.period_s) + 2)

    def horizon_s(self, rtt_s: float) -> float:
        """The round trip beyond the designed one period (0: nothing to compensate; NaN rtt: 0)."""
        excess = rtt_s - self.period_s
        return min(excess, MAX_HORIZON_S) if excess > MIN_EXCESS_PERIODS * self.period_s else 0.0

    def sent(self, t_s: float, acceleration_m_s2: np.ndarray) -> None:
        """Record an acceleration setpoint as sent."""
        self._sent.append((float(t_s), np.asarray(acceleration_m_s2, dtype=float)))

    def predict(self, now_s: float, horizon_s: float, pos_m: np.ndarray, vel_m_s: np.ndarray):
        """(position, velocity) `horizon_s` ahead: the setpoints sent in the last horizon_s, one
        control period each, oldest first; none sent then (not flying the law): constant velocity."""
        if horizon_s <= 0.0:
            return pos_m, vel_m_s
        n = max(1, round(horizon_s / self.period_s))
        dt = horizon_s / n
        acc = [a for t, a in self._sent if t > now_s - horizon_s - 1e-9][-n:]
        acc = [np.zeros(3)] * (n - len(acc)) + acc
        p, v = np.array(pos_m, dtype=float), np.array(vel_m_s, dtype=float)
        for a in acc:
            p += v * dt + 0.5 * a * dt * dt
            v += a * dt
        return p, v
