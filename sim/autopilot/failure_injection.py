"""MAV_CMD_INJECT_FAILURE as PX4 v1.14 SITL answers it, on the simulated vehicles.

PX4 splits the work: mavlink_receiver refuses the command with DENIED while SYS_FAILURE_EN is 0;
with it set, the command goes to the modules that own a unit and each acks what it handles:
- motors (commander's failure detector): OK and OFF for instance 0 (all) or 1..8 (one), WRONG
  (ESC telemetry scaled; here nothing streams ESC_STATUS, so it is accepted without effect);
  OK outside 0..8 is UNSUPPORTED, OFF outside it ACCEPTED and does nothing, other types UNSUPPORTED;
- GNSS (the simulator): OK, OFF, STUCK, WRONG; other types UNSUPPORTED;
- MAVLink signal (PX4 leaves it to the simulator): OFF cuts the robot's companion link, OK
  restores it.
Units no module here handles are answered UNSUPPORTED (PX4 sends no ack at all for those and the
client times out; an answer is what a ground station can act on). Motor and link faults go
through `FaultWorld`, the same world actions the mission's motor_failure / link_loss events use.
The GNSS fault lives in the estimator (`StateEstimator.gnss_fault`, docs/MAVLINK.md says what
each does to the estimate and to GPS_RAW_INT).
"""
from __future__ import annotations

import math
from typing import Optional, Protocol, Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from protocol.mav_enums import MavResult

M = mavlink
ESC_MAX = 8                      # PX4 esc_status_s::CONNECTED_ESC_MAX
MOTORS = 4                       # the quadrotor's motors (PX4 numbering 1..4)
GNSS_TYPES = (M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_STUCK, M.FAILURE_TYPE_WRONG)


class FaultWorld(Protocol):
    """The world actions a fault takes (sim.swarm_events.MissionEvents implements them)."""
    def fail_motor(self, i: int, motor: Optional[int], by: str) -> None: ...
    def restore_motor(self, i: int, motor: Optional[int], by: str) -> None: ...
    def cut_link(self, i: int, cut: bool, by: str) -> None: ...


class ParamReader(Protocol):
    def get(self, name: str) -> float: ...


class GnssFaults(Protocol):
    """The estimator's per-vehicle GNSS fault (FAILURE_TYPE_*; 0 = OK)."""
    gnss_fault: np.ndarray

    def set_gnss_fault(self, i: int, failure_type: int) -> None: ...


def _px4_int(x: float) -> Optional[int]:
    """PX4's `static_cast<int>(param + 0.5f)`; None for a value that is no number."""
    return int(math.floor(x + 0.5)) if math.isfinite(x) else None


class FailureInjector:
    """One per swarm: `inject(i, param1, param2, param3)` -> the MAV_RESULT PX4 would ack."""

    def __init__(self, params: Sequence[ParamReader], world: FaultWorld, gnss: GnssFaults):
        self.params, self.world, self.gnss = list(params), world, gnss

    def enabled(self, i: int) -> bool:
        return int(self.params[i].get("SYS_FAILURE_EN")) == 1

    def inject(self, i: int, unit_f: float, type_f: float, instance_f: float) -> int:
        if not self.enabled(i):
            return MavResult.DENIED
        unit, ftype, inst = _px4_int(unit_f), _px4_int(type_f), _px4_int(instance_f)
        if unit is None or ftype is None or inst is None:
            return MavResult.UNSUPPORTED
        if unit == M.FAILURE_UNIT_SYSTEM_MOTOR:
            return self._motor(i, ftype, inst)
        if unit == M.FAILURE_UNIT_SENSOR_GPS:
            if ftype not in GNSS_TYPES:
                return MavResult.UNSUPPORTED
            self.gnss.set_gnss_fault(i, ftype)
            return MavResult.ACCEPTED
        if unit == M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL:
            if ftype not in (M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF):
                return MavResult.UNSUPPORTED
            self.world.cut_link(i, ftype == M.FAILURE_TYPE_OFF, by="MAVLink")
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED

    def _motor(self, i: int, ftype: int, inst: int) -> int:
        one = 1 <= inst <= ESC_MAX
        if ftype == M.FAILURE_TYPE_OK:
            if not (inst == 0 or one):
                return MavResult.UNSUPPORTED
            if inst <= MOTORS:
                self.world.restore_motor(i, None if inst == 0 else inst, by="MAVLink")
            return MavResult.ACCEPTED
        if ftype == M.FAILURE_TYPE_OFF:
            if inst == 0 or (one and inst <= MOTORS):
                self.world.fail_motor(i, None if inst == 0 else inst, by="MAVLink")
            return MavResult.ACCEPTED          # PX4: also for an ESC this airframe lacks
        if ftype == M.FAILURE_TYPE_WRONG:
            return MavResult.ACCEPTED          # ESC telemetry only: no ESC_STATUS streamed here
        return MavResult.UNSUPPORTED

    def gnss_fault(self, i: int) -> int:
        return int(self.gnss.gnss_fault[i])

    def gps_raw_int(self, i: int, fields: tuple) -> Optional[tuple]:
        """GPS_RAW_INT's fields (pymavlink order) under vehicle i's GNSS fault: None (not sent)
        while OFF, as PX4 streams it only on a new fix; WRONG: PX4's simulator offsets
        (+1 deg latitude and longitude, +100 m MSL, -100 m ellipsoid); STUCK: the held estimate
        already repeats the frozen fix."""
        fault = self.gnss_fault(i)
        if fault == M.FAILURE_TYPE_OFF:
            return None
        if fault == M.FAILURE_TYPE_WRONG:
            f = list(fields)
            f[2] = min(f[2] + 10_000_000, 900_000_000)
            f[3] = min(f[3] + 10_000_000, 1_800_000_000)
            f[4] += 100_000
            f[10] -= 100_000
            return tuple(f)
        return fields
