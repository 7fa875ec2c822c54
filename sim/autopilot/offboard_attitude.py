"""PX4 offboard attitude and body-rate control (SET_ATTITUDE_TARGET) for N vehicles.

PX4's mavlink receiver turns an attitude target into a vehicle_attitude_setpoint (quaternion,
collective thrust, yaw-rate feed-forward) and a body-rate target into a vehicle_rates_setpoint;
in OFFBOARD the position controller then does not run and the attitude (or rate) controller
takes the setpoint directly. Here the position controller keeps running on a zero-acceleration
setpoint (so a later position setpoint starts from a hover attitude) and its attitude / thrust
output (or the attitude controller's rate output) is replaced for the vehicles whose newest
offboard setpoint is an attitude target.

Takeoff: PX4 leaves "landed" as soon as the commanded thrust rises; here the takeoff trigger
fires when the commanded thrust exceeds the land detector's low-thrust level.
"""
from __future__ import annotations

import math

import numpy as np

from sim.autopilot.api import CommandResult, OffboardAttitude

NONE, ATTITUDE, RATES = 0, 1, 2


class AttitudeStream:
    """Latest attitude target per vehicle: `kind` (N,) NONE / ATTITUDE / RATES, `q` (N, 4) wxyz
    FLU in ENU, `thrust` (N,) normalised, `rates` (N, 3) FLU rad/s (0 where not set),
    `yaw_rate` (N,) rad/s about up (0 when not set)."""

    def __init__(self, n: int):
        self.kind = np.zeros(n, dtype=np.int64)
        self.q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self.thrust = np.zeros(n)
        self.rates = np.zeros((n, 3))
        self.yaw_rate = np.zeros(n)

    def record(self, i: int, sp: OffboardAttitude) -> CommandResult:
        """DENIED (and nothing changes) for a non-finite or zero quaternion, a thrust outside
        [0, 1], or non-finite / absurd (> 100 rad/s) rates."""
        try:
            thrust = float(sp.thrust)
            rates = [float(c) for c in sp.body_rates_rad_s]
            yaw_rate = float(sp.yaw_rate_rad_s)
            q = None if sp.quaternion_wxyz is None else [float(c) for c in sp.quaternion_wxyz]
        except (TypeError, ValueError):
            return CommandResult.DENIED
        if not 0.0 <= thrust <= 1.0 or len(rates) != 3 or any(abs(r) > 100.0 for r in rates if r == r):
            return CommandResult.DENIED
        if yaw_rate == yaw_rate and not abs(yaw_rate) <= 100.0:
            return CommandResult.DENIED
        if q is not None:
            norm = math.sqrt(sum(c * c for c in q)) if len(q) == 4 else math.nan
            if not (math.isfinite(norm) and norm > 1e-6):
                return CommandResult.DENIED
            w, x, y, z = (c / norm for c in q)
            if w < 0:
                w, x, y, z = -w, -x, -y, -z
            self.q[i] = (w, x, y, z)
            self.yaw_rate[i] = yaw_rate if yaw_rate == yaw_rate else 0.0
            self.kind[i] = ATTITUDE
        else:
            if all(r != r for r in rates):
                return CommandResult.DENIED
            self.rates[i] = [r if r == r else 0.0 for r in rates]
            self.kind[i] = RATES
        self.thrust[i] = thrust
        return CommandResult.ACCEPTED


def active(stream: AttitudeStream, mode: np.ndarray, offboard: int) -> np.ndarray:
    """(N,) bool: in OFFBOARD with an attitude or rate target as the newest setpoint."""
    return (stream.kind != NONE) & (mode == offboard)


def want_takeoff(stream: AttitudeStream, on: np.ndarray, thr_min: np.ndarray, hover: np.ndarray) -> np.ndarray:
    """The takeoff trigger of an attitude target: thrust above the land detector's low-thrust
    level (MPC_THR_MIN + 0.3 (hover - MPC_THR_MIN))."""
    return on & (stream.thrust > thr_min + (hover - thr_min) * 0.3)


def override_attitude(stream: AttitudeStream, on: np.ndarray, att_sp: np.ndarray, collective: np.ndarray,
                      yaw_rate_ff: np.ndarray) -> None:
    """Attitude targets replace the position controller's attitude setpoint, collective and
    yaw-rate feed-forward (in place) where `on`; rate targets replace the collective."""
    att = on & (stream.kind == ATTITUDE)
    att_sp[att] = stream.q[att]
    yaw_rate_ff[att] = stream.yaw_rate[att]
    collective[on] = stream.thrust[on]
