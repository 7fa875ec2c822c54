"""Delivery centring: each robot trims its own copy of the reference onto where it sees the payload.

`controller.delivery` (mission/schema_controller.py, docs/CONTROL.md "Delivery centring"). The
shared reference q_0(t) (flightstack/control/reference.py) is open loop on the payload: after a
robot leaves, the survivors' ring (and the payload under it) settles off the reference and nothing
else puts the payload back over the target before the release. While the reference is slow
(goal goto / hold / lower with the reference's horizontal speed at most `centre_speed_m_s`) and
the robot carries in TRANSPORT with a fresh own state and its own camera seeing the payload, the
robot integrates its perceived payload's offset from the PLANNED payload point, low-passed
(`centre_filter_s`, against the swing), into a trim that shifts its reference the other way:

    e_f += min(1, dt / centre_filter_s) (p_hat - p_ref - e_f)           (horizontal; z below)
    trim -= e_f dt / centre_tau_s,  |trim_xy| <= centre_max_m,  -descend_max_m <= trim_z <= 0

and hands the outer loop the reference with q_0 (the formation centre, node layer) shifted by the
trim; the payload point keeps its planned horizontal position, because it is what the loops measure
the payload's error against (the outer loops' own slow centre integral, `centre_integral`: shifted
too, it would integrate the payload's offset from the trimmed point and unwind the trim, which in a
point-mass swarm overshoots 0.8 m on a 1.1 m step against 0.3 m with q_0 alone). Velocity and
acceleration as planned. `descend_max_m` > 0 trims the altitude too, downwards only: a payload
hanging above its reference at the end of the lowering is taken further down instead of being
released in the air. Otherwise (payload unseen, link stale, another phase or goal, a fast
reference) the trim is held as it is. Nothing crosses between robots: every robot sees the same
payload with its own camera noise, so the trims agree to within that noise. Applied to the
reference, it acts on every outer loop alike through q_0; the payload leader's slots hang on the
payload point (its own k_e correction already closes the loop on the perceived payload), so for it
only the altitude trim acts.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Optional

import numpy as np

from flightstack.control.types import ReferenceSample
from mission.schema import DeliveryControl

SLOW_GOALS = ("goto", "hold", "lower")
MAX_DT_S = 0.1                 # a gap in the steps (a late tick) counts at most this long


class DeliveryCentring:
    """One robot's trim of its reference (module doc); `update` once per control step."""

    def __init__(self, cfg: DeliveryControl):
        if cfg.centre_tau_s is None:
            raise ValueError("controller.delivery.centre_tau_s is None: delivery centring is off")
        self.tau_s = float(cfg.centre_tau_s)
        self.filter_s = float(cfg.centre_filter_s)
        self.max_m = float(cfg.centre_max_m)
        self.speed_m_s = float(cfg.centre_speed_m_s)
        self.descend_max_m = float(cfg.descend_max_m)
        self.trim_m = np.zeros(3)
        self._err_m: Optional[np.ndarray] = None     # low-passed perceived offset (None: not started)
        self._t_last_s = math.nan

    def gate(self, ref: ReferenceSample, goal_kind: str) -> bool:
        """The reference is slow enough to centre on: a goto, hold or lower goal with the
        reference's horizontal speed at most centre_speed_m_s."""
        v = ref.q0_vel_m_s
        return goal_kind in SLOW_GOALS and math.hypot(float(v[0]), float(v[1])) <= self.speed_m_s

    def update(self, ref: ReferenceSample, goal_kind: str, payload_m, carrying: bool) -> ReferenceSample:
        """The planned `ref` shifted by this step's trim. payload_m: the own perceived payload
        centre (None: unseen); carrying: TRANSPORT, hooked on, own state fresh. Integrates only
        while both and `gate` hold; the low-pass restarts after every pause."""
        t = float(ref.t_s)
        dt = min(MAX_DT_S, max(0.0, t - self._t_last_s)) if self._t_last_s == self._t_last_s else 0.0
        self._t_last_s = t
        if payload_m is None or not carrying or not self.gate(ref, goal_kind) or not (t == t):
            self._err_m = None
        else:
            e = np.asarray(payload_m, dtype=float) - np.asarray(ref.payload_ref_m, dtype=float)
            if not np.all(np.isfinite(e)):
                self._err_m = None
            elif self._err_m is None:
                self._err_m = e
            else:
                self._err_m = self._err_m + min(1.0, dt / self.filter_s) * (e - self._err_m)
                self._integrate(dt)
        if not self.trim_m.any():
            return ref
        pay_ref = np.asarray(ref.payload_ref_m, dtype=float).copy()
        pay_ref[2] += self.trim_m[2]
        return replace(ref, q0_m=np.asarray(ref.q0_m, dtype=float) + self.trim_m, payload_ref_m=pay_ref)

    def _integrate(self, dt: float) -> None:
        tr = self.trim_m - self._err_m * (dt / self.tau_s)
        n = math.hypot(float(tr[0]), float(tr[1]))
        if n > self.max_m:
            tr[:2] *= self.max_m / n
        tr[2] = min(0.0, max(-self.descend_max_m, float(tr[2]))) if self.descend_max_m > 0 else 0.0
        self.trim_m = tr
