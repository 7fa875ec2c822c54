"""Own state predicted across the autopilot link's delay (a Smith predictor).

The outer loop flies acceleration setpoints on the vehicle's own position and velocity, both of
which cross the MAVLink link: on a radio with latency the state the stack reads is old and its
setpoint acts late. The loop was designed with one control period between a setpoint and its
effect (the lockstep pipe's round trip); the horizon is the delay beyond that, and `predict`
carries the received state over it with the acceleration the vehicle flies in that time.

- Horizon: the measured round trip (TIMESYNC, smoothed) minus one period, plus how much older
  this tick's own-state sample is than a sample usually is on arrival. The sample's age comes
  from its own time stamp (LOCAL_POSITION_NED time_boot_ms on the vehicle clock, brought to ours
  with the TIMESYNC offset: `AutopilotLink.state_age_s`), so a tick whose sample was lost or
  came late on a jittery link is predicted further; the clock offset cancels in that
  difference. Without stamps (NaN age) the round trip alone sets it.
- Acceleration: in each predicted step the setpoint the vehicle's acceleration follows then:
  sent the uplink delay plus VEHICLE_RESPONSE_S (its attitude loops) earlier.
- What the vehicle does beyond its setpoints (the cable's pull that the law compensates, wind
  drag, thrust errors) is estimated from the samples themselves: the velocity change over the
  last DISTURBANCE_WINDOW_S of samples minus the setpoints in force meanwhile (a disturbance
  observer, `disturbance_m_s2`); `disturbance_gain` of it is added to each predicted step
  (default DISTURBANCE_GAIN: off, see there).
No excess round trip (a perfect link, within half a period): the state passes unchanged.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from flightstack.control.types import all_finite

MIN_EXCESS_PERIODS = 0.5        # round trips within half a control period of the designed one are not compensated
MAX_HORIZON_S = 1.0             # beyond this the prediction is worse than the delay
DISTURBANCE_WINDOW_S = 1.0      # velocity change over this long of samples -> unmodelled acceleration
VEHICLE_RESPONSE_S = 0.06       # the vehicle's acceleration follows an acceleration setpoint this much later
                                # (attitude and rate loops tilting the thrust). Flown with 0 / 0.06 / 0.12 s
                                # (docs/LINKS.md): 0.06 s best on both the faults base at 61 ms and
                                # hover_short at 100 ms + 10 % loss; a pure-delay fit of the response gives 0.12-0.14 s.
                                # No PX4 parameter: it follows from the attitude and rate gains (MC_ROLL_P, MC_ROLLRATE_*),
                                # and a companion computer does not know the vehicle's (this is the stack's model of it)
AGE_GAIN = 0.05                 # smoothing of the usual arrival age, per fresh sample (~20 samples)
MAX_DISTURBANCE_M_S2 = 5.0      # an estimate beyond this is a manoeuvre the observer cannot follow
DISTURBANCE_GAIN = 0.0          # share of the estimate added to the prediction: off by default. With 1:
                                # faults base at 61 ms 5 contacts (0: 17), but carry_short at 100 ms + 20 %
                                # loss 3 contacts (0: none) - docs/LINKS.md


class DelayPredictor:
    def __init__(self, control_period_s: float, *, disturbance_gain: float = DISTURBANCE_GAIN):
        self.period_s = float(control_period_s)
        self.disturbance_gain = float(disturbance_gain)
        n_sent = int((MAX_HORIZON_S + DISTURBANCE_WINDOW_S + VEHICLE_RESPONSE_S + 0.5) / self.period_s) + 4
        self._sent: deque[tuple[float, np.ndarray]] = deque(maxlen=n_sent)
        self._samples: deque[tuple[float, np.ndarray]] = deque(maxlen=int(2 * DISTURBANCE_WINDOW_S / self.period_s) + 4)
        self._last_stamp = math.nan
        self.age_s = math.nan                  # this tick's own-state age (NaN: not stamped)
        self.arrival_age_s = math.nan          # smoothed age of a sample on arrival
        self.disturbance_m_s2 = np.zeros(3)    # acceleration beyond the setpoints (ENU)
        self._uplink_s = self.period_s

    def observe(self, now_s: float, age_s: float, vel_m_s: np.ndarray, rtt_s: float = math.nan) -> None:
        """This tick's own-state sample: its age (NaN: unknown) and velocity. A new sample (its
        stamp moved) updates the arrival age and the disturbance estimate."""
        self.age_s = float(age_s)
        if age_s != age_s or not all_finite(vel_m_s):
            return
        stamp = now_s - age_s                 # when it was sampled, on our clock
        if self._last_stamp == self._last_stamp and abs(stamp - self._last_stamp) < 1e-4:
            return                            # the same sample as last tick
        self._last_stamp = stamp
        self.arrival_age_s = age_s if self.arrival_age_s != self.arrival_age_s else \
            (1.0 - AGE_GAIN) * self.arrival_age_s + AGE_GAIN * age_s
        if rtt_s == rtt_s:                    # a setpoint sent now acts this long after: the round trip less the way down
            self._uplink_s = max(self.period_s, rtt_s - self.arrival_age_s)
        if self.disturbance_gain == 0.0:
            return                            # unused: not estimated (it walks the sent setpoints every sample)
        s = self._samples
        if s and not 0.0 < stamp - s[-1][0] <= DISTURBANCE_WINDOW_S:
            s.clear()                         # a gap (link lost) or a clock jump: start afresh
        s.append((stamp, np.array(vel_m_s, dtype=float)))
        while len(s) > 2 and stamp - s[1][0] >= DISTURBANCE_WINDOW_S:
            s.popleft()
        t0, v0 = s[0]
        span = stamp - t0
        if span >= 0.5 * DISTURBANCE_WINDOW_S:
            d = ((s[-1][1] - v0) - self._flown(t0, stamp)) / span
            n = float(np.linalg.norm(d))
            self.disturbance_m_s2 = d if n <= MAX_DISTURBANCE_M_S2 else d * (MAX_DISTURBANCE_M_S2 / n)

    def _flown(self, t0: float, t1: float) -> np.ndarray:
        """Integral over sample times [t0, t1] of the acceleration setpoints the vehicle flew
        then (each acts from its send time plus the uplink delay and the vehicle's response
        time until the next one acts)."""
        out = np.zeros(3)
        up = self._uplink_s + VEHICLE_RESPONSE_S
        sent = list(self._sent)
        for k, (ts, a) in enumerate(sent):
            start = ts + up
            end = sent[k + 1][0] + up if k + 1 < len(sent) else t1
            lo, hi = max(start, t0), min(end, t1)
            if hi > lo:
                out += a * (hi - lo)
        return out

    def horizon_s(self, rtt_s: float) -> float:
        """The delay beyond the designed one period (0: nothing to compensate; NaN rtt: 0): the
        round trip's excess, plus this tick's sample being older than usual."""
        excess = rtt_s - self.period_s
        if not excess > MIN_EXCESS_PERIODS * self.period_s:
            return 0.0
        late = self.age_s - self.arrival_age_s
        if late == late:
            excess = max(0.0, excess + late)
        return min(excess, MAX_HORIZON_S)

    def sent(self, t_s: float, acceleration_m_s2: np.ndarray | None) -> None:
        """Record an acceleration setpoint as sent; None: a setpoint the autopilot's own loops
        fly (position/velocity), whose acceleration the disturbance estimate then takes in."""
        a = np.zeros(3) if acceleration_m_s2 is None else np.asarray(acceleration_m_s2, dtype=float)
        self._sent.append((float(t_s), a))

    def _acting(self, t_s: float) -> np.ndarray:
        """The acceleration setpoint the vehicle's acceleration follows at local time t_s: the
        newest sent at or before t_s - uplink - response (none then: zero)."""
        t_sent = t_s - self._uplink_s - VEHICLE_RESPONSE_S
        a = None
        for ts, acc in reversed(self._sent):
            if ts <= t_sent + 1e-9:
                a = acc
                break
        return np.zeros(3) if a is None else a

    def predict(self, now_s: float, horizon_s: float, pos_m: np.ndarray, vel_m_s: np.ndarray):
        """(position, velocity) `horizon_s` ahead, over the time up to when a setpoint sent now
        acts (less the designed period): in each control period the acceleration the vehicle
        has then (`_acting`: the setpoints as sent, late by the uplink and the vehicle's
        response) plus the estimated disturbance."""
        if horizon_s <= 0.0:
            return pos_m, vel_m_s
        n = max(1, round(horizon_s / self.period_s))
        dt = horizon_s / n
        t_end = now_s + self._uplink_s - self.period_s
        d = self.disturbance_gain * self.disturbance_m_s2
        p, v = np.array(pos_m, dtype=float), np.array(vel_m_s, dtype=float)
        for k in range(n):
            a = self._acting(t_end - horizon_s + (k + 0.5) * dt) + d
            p += v * dt + 0.5 * a * dt * dt
            v += a * dt
        return p, v
