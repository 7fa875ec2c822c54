"""MAVLink enum values both ends act on (values as in MAVLink's common.xml; pymavlink's dialect
has the same numbers, tests/test_mavlink_contract.py checks them), as typed enums.
"""
from __future__ import annotations

import enum


class MavResult(enum.IntEnum):
    """MAV_RESULT: COMMAND_ACK.result."""
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5            # not final: a later ack follows
    CANCELLED = 6


class MavLandedState(enum.IntEnum):
    """MAV_LANDED_STATE: EXTENDED_SYS_STATE.landed_state."""
    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


def landed_state_name(value: int) -> str:
    """The MavLandedState name of `value`; "UNDEFINED" for values outside the enum."""
    try:
        return MavLandedState(value).name
    except ValueError:
        return MavLandedState.UNDEFINED.name


# MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming/disarming (MAVLink spec, PX4, MAVSDK's kill).
ARM_FORCE_MAGIC = 21196
