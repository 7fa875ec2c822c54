"""MAV_CMD_DO_REPOSITION, MAV_CMD_DO_ORBIT and MAV_CMD_DO_CHANGE_SPEED: ground-station
guidance commands turned into autopilot calls (`GuidedBank`, `sim.autopilot.guided`).

Coordinates: COMMAND_INT carries latitude / longitude as 1e-7 deg integers in x / y and the
altitude in z, AMSL in MAV_FRAME_GLOBAL(_INT) or above home in MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT);
COMMAND_LONG carries degrees in param5 / param6 and an AMSL altitude in param7 (as PX4 reads
it). NaN (COMMAND_LONG) or INT32_MAX (COMMAND_INT) means "not given": keep the current value.
Acks follow PX4 (Commander, navigator, FlightTaskOrbit): see docs/MAVLINK.md.
"""
from __future__ import annotations

import math
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from protocol import frames
from protocol.mav_enums import MavResult
from sim.mavlink.commands import Ack, CommandService
from sim.mavlink.offboard import global_to_local_ned

M = mavlink
REPOSITION_CHANGE_MODE = 1          # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE: the only flag PX4 knows
_INT_UNSET = (2 ** 31 - 1, 0x7FF80000)


class GuidedBank(Protocol):
    """The autopilot calls (`AutopilotBank`'s), ENU metres from home; each returns a MAV_RESULT."""
    def reposition(self, i: int, target_m, yaw_rad: float = math.nan, speed_m_s: float = math.nan) -> int: ...
    def orbit(self, i: int, radius_m: float, velocity_m_s: float, yaw_behaviour: float, center_m,
              alt_m: float) -> int: ...
    def change_speed(self, i: int, speed_type: float, speed_m_s: float) -> int: ...


class GuidedCommands:
    """The three handlers of one vehicle, added to its CommandService by `register`."""

    def __init__(self, index: int, bank: GuidedBank, home):
        self.index, self.bank, self.home = index, bank, home

    def _target_enu(self, p, frame) -> tuple[list | None, str]:
        """ENU target (NaN: keep) from param5..7, or (None, reason)."""
        if frame is None:                              # COMMAND_LONG: degrees, AMSL
            lat, lon, alt, frame = p[4], p[5], p[6], M.MAV_FRAME_GLOBAL
        else:
            lat = math.nan if int(p[4]) in _INT_UNSET else p[4] * 1e-7
            lon = math.nan if int(p[5]) in _INT_UNSET else p[5] * 1e-7
            alt = p[6]
        have_xy = math.isfinite(lat) and math.isfinite(lon)
        have_z = math.isfinite(alt)
        if not (have_xy or have_z):
            return [math.nan] * 3, ""
        home = self.home
        ned, reason = global_to_local_ned(lat if have_xy else home.lat_deg, lon if have_xy else home.lon_deg,
                                          alt if have_z else 0.0, frame, home)
        if ned is None:
            return None, reason
        enu = [float(c) for c in frames.ned_to_enu(ned)]
        return [enu[0] if have_xy else math.nan, enu[1] if have_xy else math.nan, enu[2] if have_z else math.nan], ""

    def reposition(self, p, ops, frame):
        """PX4 1.14: param2 must be exactly CHANGE_MODE (else UNSUPPORTED); Hold refused ->
        TEMPORARILY_REJECTED; bad coordinates -> DENIED (PX4 would project them)."""
        flags = p[1]
        if not math.isfinite(flags) or int(flags) != REPOSITION_CHANGE_MODE:
            return [Ack(MavResult.UNSUPPORTED)]
        target, reason = self._target_enu(p, frame)
        if target is None:
            return [Ack(MavResult.DENIED)]
        yaw = frames.yaw_ned_to_enu(p[3]) if math.isfinite(p[3]) else math.nan
        return [Ack(int(self.bank.reposition(self.index, target, yaw, p[0] if math.isfinite(p[0]) else math.nan)))]

    def orbit(self, p, ops, frame):
        target, reason = self._target_enu(p, frame)
        if target is None:
            return [Ack(MavResult.DENIED)]
        return [Ack(int(self.bank.orbit(self.index, p[0], p[1], p[2], (target[0], target[1]), target[2])))]

    def change_speed(self, p, ops, frame):
        return [Ack(int(self.bank.change_speed(self.index, p[0], p[1])))]


def register(service: CommandService, bank: GuidedBank, home) -> GuidedCommands:
    """Add the guidance handlers to `service` (one vehicle's); returns them."""
    g = GuidedCommands(service.index, bank, home)
    service.handlers[M.MAV_CMD_DO_REPOSITION] = g.reposition
    service.handlers[M.MAV_CMD_DO_ORBIT] = g.orbit
    service.handlers[M.MAV_CMD_DO_CHANGE_SPEED] = g.change_speed
    return g

