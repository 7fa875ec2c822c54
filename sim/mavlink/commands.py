"""COMMAND_LONG / COMMAND_INT / SET_MODE handling with PX4's COMMAND_ACK results.

The service turns a command into autopilot calls (`AutopilotBank` methods, which return the
MAV_RESULT) and into endpoint operations (request a message, change a stream interval,
actuate the gripper) through the small `CommandOps` interface the endpoint implements.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Protocol

from pymavlink.dialects.v20 import common as mavlink

from protocol import px4_modes
from protocol.mav_enums import ARM_FORCE_MAGIC, MavResult
from sim.autopilot.api import FlightMode
from sim.autopilot.navigator import VehicleNav

M = mavlink
_RELATIVE_ALT_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass
class Ack:
    result: int
    progress: int = 0
    result_param2: int = 0


class CommandBank(Protocol):
    """The autopilot calls commands turn into (`AutopilotBank`'s): each returns a MAV_RESULT."""
    def arm(self, i: int, force: bool = False) -> int: ...
    def disarm(self, i: int, force: bool = False) -> int: ...
    def takeoff(self, i: int, altitude_m: Optional[float] = None) -> int: ...
    def land(self, i: int) -> int: ...
    def hold(self, i: int) -> int: ...
    def set_mode(self, i: int, mode: FlightMode) -> int: ...
    def nav(self, i: int) -> VehicleNav: ...        # mission store (DO_SET_MISSION_CURRENT)


class CommandOps(Protocol):
    """What the endpoint offers the command service (all on the requesting link)."""
    def send_message_now(self, msg_id: int) -> bool: ...
    def set_message_interval(self, msg_id: int, interval_us: float) -> bool: ...
    def send_message_interval(self, msg_id: int) -> None: ...
    def gripper(self, action: float) -> list[Ack]: ...
    def inject_failure(self, unit: float, failure_type: float, instance: float) -> Ack: ...


def _round(x: float) -> Optional[int]:
    return int(round(x)) if math.isfinite(x) else None


class CommandService:
    """One vehicle's command handling. `handle` returns the acks to send, in order."""

    def __init__(self, index: int, bank: CommandBank, home_alt_m: float):
        self.index = index
        self.bank = bank
        self.home_alt_m = float(home_alt_m)
        self.handlers = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            M.MAV_CMD_NAV_LAND: self._land,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda p, ops, frame: [Ack(int(bank.set_mode(index, FlightMode.RTL)))],
            M.MAV_CMD_MISSION_START: lambda p, ops, frame: [Ack(int(bank.set_mode(index, FlightMode.MISSION)))],
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_mission_current,
            M.MAV_CMD_DO_SET_MODE: self._set_mode_cmd,
            M.MAV_CMD_DO_GRIPPER: self._gripper,
            M.MAV_CMD_INJECT_FAILURE: self._inject_failure,
            M.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_interval,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._capabilities,
        }

    def handle(self, command: int, params: list[float], ops: CommandOps, frame: Optional[int] = None) -> list[Ack]:
        """params: param1..param7 (COMMAND_INT's x, y as ints, z as param7)."""
        h = self.handlers.get(int(command))
        if h is None:
            return [Ack(MavResult.UNSUPPORTED)]
        return h(params, ops, frame)

    # --- flight ------------------------------------------------------------------------------
    def _arm_disarm(self, p, ops, frame):
        action = _round(p[0])
        force = _round(p[1]) == ARM_FORCE_MAGIC
        if action == 1:
            return [Ack(int(self.bank.arm(self.index, force=force)))]
        if action == 0:
            return [Ack(int(self.bank.disarm(self.index, force=force)))]
        return [Ack(MavResult.DENIED)]

    def _takeoff(self, p, ops, frame):
        alt = p[6]
        if not math.isfinite(alt):
            rel = None                                   # -> MIS_TAKEOFF_ALT
        elif frame in _RELATIVE_ALT_FRAMES:
            rel = float(alt)
        else:
            rel = float(alt) - self.home_alt_m           # PX4: param7 is AMSL
        if rel is not None and not (-100.0 < rel < 10000.0):
            return [Ack(MavResult.DENIED)]
        return [Ack(int(self.bank.takeoff(self.index, rel)))]

    def _set_mission_current(self, p, ops, frame):
        """param1 the item (-1: keep), as PX4's navigator; not in the mission -> DENIED."""
        seq = _round(p[0])
        if seq == -1:
            return [Ack(MavResult.ACCEPTED)]
        ok = seq is not None and self.bank.nav(self.index).set_current(seq)
        return [Ack(MavResult.ACCEPTED if ok else MavResult.DENIED)]

    def _land(self, p, ops, frame):
        return [Ack(int(self.bank.land(self.index)))]

    def set_mode(self, base_mode: int, main: int, sub: int) -> int:
        """MAV_RESULT of switching to PX4 custom mode (main, sub)."""
        if not base_mode & px4_modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MavResult.UNSUPPORTED
        i, b = self.index, self.bank
        if main == px4_modes.MAIN_AUTO:
            if sub == px4_modes.SUB_AUTO_LOITER:
                return int(b.hold(i))
            if sub == px4_modes.SUB_AUTO_TAKEOFF:
                return int(b.takeoff(i, None))
            if sub == px4_modes.SUB_AUTO_LAND:
                return int(b.land(i))
            if sub == px4_modes.SUB_AUTO_MISSION:
                return int(b.set_mode(i, FlightMode.MISSION))
            if sub == px4_modes.SUB_AUTO_RTL:
                return int(b.set_mode(i, FlightMode.RTL))
            return MavResult.UNSUPPORTED
        mode = {px4_modes.MAIN_MANUAL: FlightMode.MANUAL, px4_modes.MAIN_POSCTL: FlightMode.POSCTL,
                px4_modes.MAIN_ALTCTL: FlightMode.ALTCTL, px4_modes.MAIN_OFFBOARD: FlightMode.OFFBOARD}.get(main)
        if mode is None:
            return MavResult.UNSUPPORTED
        return int(b.set_mode(i, mode))

    def _set_mode_cmd(self, p, ops, frame):
        base, main, sub = _round(p[0]), _round(p[1]), _round(p[2])
        if base is None or main is None:
            return [Ack(MavResult.DENIED)]
        return [Ack(int(self.set_mode(base, main, sub or 0)))]

    def _gripper(self, p, ops, frame):
        return ops.gripper(p[1])                  # sim/mavlink/gripper.py: PX4's payload deliverer

    def _inject_failure(self, p, ops, frame):
        return [ops.inject_failure(p[0], p[1], p[2])]   # sim/autopilot/failure_injection.py

    # --- messages ----------------------------------------------------------------------------
    def _request_message(self, p, ops, frame):
        msg_id = _round(p[0])
        if msg_id is None or not ops.send_message_now(msg_id):
            return [Ack(MavResult.DENIED)]
        return [Ack(MavResult.ACCEPTED)]

    def _set_interval(self, p, ops, frame):
        msg_id = _round(p[0])
        if msg_id is None or not math.isfinite(p[1]) or not ops.set_message_interval(msg_id, p[1]):
            return [Ack(MavResult.DENIED)]
        return [Ack(MavResult.ACCEPTED)]

    def _get_interval(self, p, ops, frame):
        msg_id = _round(p[0])
        if msg_id is None or not 0 <= msg_id < 2 ** 24:
            return [Ack(MavResult.DENIED)]
        ops.send_message_interval(msg_id)
        return [Ack(MavResult.ACCEPTED)]

    def _capabilities(self, p, ops, frame):
        if _round(p[0]) != 1:
            return [Ack(MavResult.DENIED)]
        ops.send_message_now(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        return [Ack(MavResult.ACCEPTED)]
