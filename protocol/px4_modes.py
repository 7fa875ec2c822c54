"""PX4 flight modes as they appear on MAVLink (the PX4 protocol, not simulator internals).

HEARTBEAT.custom_mode packs PX4's main mode in bits 16..23 and its sub mode in bits 24..31
(px4_custom_mode.h). Mode names are MAVSDK's `telemetry.FlightMode` names so that both link
implementations report identical strings.
"""
from __future__ import annotations

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED, \
    MAIN_RATTITUDE, MAIN_SIMPLE, MAIN_TERMINATION = range(1, 11)
SUB_AUTO_READY, SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION, SUB_AUTO_RTL, SUB_AUTO_LAND, \
    _SUB_AUTO_RESERVED, SUB_AUTO_FOLLOW_TARGET, SUB_AUTO_PRECLAND, SUB_AUTO_VTOL_TAKEOFF = range(1, 11)
SUB_POSCTL_POSCTL, SUB_POSCTL_ORBIT, SUB_POSCTL_SLOW = 0, 1, 2

_MAIN_NAMES = {
    MAIN_MANUAL: "MANUAL", MAIN_ALTCTL: "ALTCTL", MAIN_POSCTL: "POSCTL", MAIN_ACRO: "ACRO",
    MAIN_OFFBOARD: "OFFBOARD", MAIN_STABILIZED: "STABILIZED", MAIN_RATTITUDE: "RATTITUDE",
    MAIN_SIMPLE: "SIMPLE", MAIN_TERMINATION: "TERMINATION",
}
_AUTO_NAMES = {
    SUB_AUTO_READY: "READY", SUB_AUTO_TAKEOFF: "TAKEOFF", SUB_AUTO_LOITER: "HOLD",
    SUB_AUTO_MISSION: "MISSION", SUB_AUTO_RTL: "RETURN_TO_LAUNCH", SUB_AUTO_LAND: "LAND",
    SUB_AUTO_FOLLOW_TARGET: "FOLLOW_ME", SUB_AUTO_PRECLAND: "PRECLAND",
    SUB_AUTO_VTOL_TAKEOFF: "VTOL_TAKEOFF",
}
_POSCTL_NAMES = {SUB_POSCTL_POSCTL: "POSCTL", SUB_POSCTL_ORBIT: "ORBIT", SUB_POSCTL_SLOW: "POSITION_SLOW"}

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


def custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode word for (main, sub)."""
    return (main << 16) | (sub << 24)


def split_custom_mode(word: int) -> tuple[int, int]:
    """(main, sub) from a HEARTBEAT custom_mode word."""
    return (word >> 16) & 0xFF, (word >> 24) & 0xFF


def decode_mode(base_mode: int, word: int) -> str:
    """Mode name for a PX4 HEARTBEAT; "UNKNOWN" if custom modes are off or the pair is unknown."""
    if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "UNKNOWN"
    main, sub = split_custom_mode(word)
    if main == MAIN_AUTO:
        return _AUTO_NAMES.get(sub, "UNKNOWN")
    if main == MAIN_POSCTL:
        return _POSCTL_NAMES.get(sub, "POSCTL")
    return _MAIN_NAMES.get(main, "UNKNOWN")


# Modes the flight stack asks for, as DO_SET_MODE (main, sub) pairs.
HOLD = (MAIN_AUTO, SUB_AUTO_LOITER)
OFFBOARD = (MAIN_OFFBOARD, 0)
POSCTL = (MAIN_POSCTL, SUB_POSCTL_POSCTL)
