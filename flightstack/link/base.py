"""The autopilot link interface the flight stack flies through.

Everything crossing this interface is ENU/FLU (the mission frame); implementations convert
to NED/FRD with `protocol.frames` at the MAVLink boundary.

Commands are non-blocking: `command_*` sends and returns a `PendingCommand` whose `result` is
filled in when the COMMAND_ACK arrives (during a later `poll`). This is what lets lockstep
simulation run the same stack in one thread; a real-time caller simply polls until done.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from protocol.mav_enums import MavResult


@dataclass
class PendingCommand:
    name: str
    sent_t_s: float
    result: Optional[int] = None        # MAV_RESULT (protocol.mav_enums.MavResult) once acknowledged
    progress: Optional[int] = None      # from IN_PROGRESS acks
    done: bool = False                  # final ack received (or timed out)
    timed_out: bool = False
    command_id: int = 0                 # MAV_CMD this is waiting for (0: not a MAVLink command)
    attempts: int = 0                   # transmissions so far (first send + retries)
    error: Optional[str] = None         # why it finished without an ack (link-side reason)

    @property
    def ok(self) -> bool:
        return self.done and self.result == MavResult.ACCEPTED


@dataclass
class LinkTelemetry:
    """Latest values decoded from the autopilot's telemetry (ENU, mission frame)."""
    t_s: float = float("nan")                  # link-local receive time of the latest message
    position_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    velocity_m_s: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    quaternion_wxyz: np.ndarray = field(default_factory=lambda: np.array([1.0, 0, 0, 0]))
    acceleration_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(3))  # HIGHRES_IMU, gravity removed, ENU
    armed: bool = False
    mode: str = "UNKNOWN"                      # "OFFBOARD", "TAKEOFF", "HOLD", "LAND", "POSCTL", "MANUAL", ...
    landed: str = "UNDEFINED"                  # "ON_GROUND", "IN_AIR", "TAKEOFF", "LANDING"
    gnss_time_us: int = 0                      # SYSTEM_TIME.time_unix_usec (shared clock of the swarm)
    gnss_time_rx_t_s: float = float("nan")     # link-local receive time of that SYSTEM_TIME
    heartbeat_t_s: float = float("nan")        # receive time of the last HEARTBEAT
    armable: bool = False
    home_geodetic: Optional[tuple[float, float, float]] = None
    ekf_origin_geodetic: Optional[tuple[float, float, float]] = None   # GPS_GLOBAL_ORIGIN: lat, lon deg, alt m AMSL
    ekf_origin_rx_t_s: float = float("nan")    # link-local receive time of that GPS_GLOBAL_ORIGIN
    position_time_boot_ms: int = -1            # vehicle clock of the applied LOCAL_POSITION_NED (-1: none)


@dataclass
class ForeignSource:
    """Another MAVLink source this link saw commanding its autopilot."""
    sysid: int
    compid: int
    first_t_s: float            # link-local time it was first seen
    last_t_s: float
    count: int
    evidence: str               # latest: "ack" (the autopilot acknowledged its command to it),
                                # "command" (its command/setpoint for our autopilot on this link)


class AutopilotLink(abc.ABC):
    """One robot's connection to its own autopilot."""

    telemetry: LinkTelemetry

    @abc.abstractmethod
    def poll(self, now_s: float) -> None:
        """Read and decode everything that has arrived; update telemetry and pending acks."""

    @abc.abstractmethod
    def command_arm(self, now_s: float, arm: bool = True, force: bool = False) -> PendingCommand: ...

    @abc.abstractmethod
    def command_takeoff(self, now_s: float, altitude_m: Optional[float] = None) -> PendingCommand:
        """altitude_m is relative to home; None lets the autopilot use MIS_TAKEOFF_ALT."""

    @abc.abstractmethod
    def command_land(self, now_s: float) -> PendingCommand: ...

    @abc.abstractmethod
    def command_hold(self, now_s: float) -> PendingCommand: ...

    @abc.abstractmethod
    def command_offboard(self, now_s: float) -> PendingCommand:
        """Switch into OFFBOARD (the setpoint stream must already be running)."""

    @abc.abstractmethod
    def command_gripper(self, now_s: float, release: bool = True) -> PendingCommand: ...

    @abc.abstractmethod
    def send_setpoint(self, now_s: float, *, position_m=None, velocity_m_s=None, acceleration_m_s2=None,
                      yaw_rad: Optional[float] = None, yaw_rate_rad_s: Optional[float] = None) -> None:
        """Stream one offboard setpoint (ENU). Fields left None (or NaN components) are not set
        (PX4 type_mask bits); yaw_rate_rad_s is about ENU up (counter-clockwise positive)."""

    def request_ekf_origin(self, now_s: float) -> PendingCommand:
        """Ask the autopilot for its EKF origin (GPS_GLOBAL_ORIGIN, into
        `telemetry.ekf_origin_geodetic`). This default: the link cannot (a finished command
        with `error` set)."""
        return PendingCommand(name="request_ekf_origin", sent_t_s=now_s, done=True,
                              error=f"{type(self).__name__} cannot request GPS_GLOBAL_ORIGIN")

    def set_ekf_origin(self, now_s: float, lat_deg: float, lon_deg: float, alt_m: float) -> bool:
        """Send SET_GPS_GLOBAL_ORIGIN (a message: no ack; the autopilot's GPS_GLOBAL_ORIGIN is
        the answer). False where the link cannot send it (this default)."""
        return False

    def round_trip_s(self) -> float:
        """Smoothed command round trip (send -> COMMAND_ACK), seconds; NaN where not measured."""
        return float("nan")

    def vehicle_clock_offset_s(self) -> float:
        """Vehicle boot clock minus the local clock, seconds (from TIMESYNC); NaN where not known."""
        return float("nan")

    def state_age_s(self, now_s: float) -> float:
        """Age at now_s of the own position/velocity in `telemetry`: now_s minus the sample's own
        time stamp (LOCAL_POSITION_NED time_boot_ms) brought to the local clock with
        `vehicle_clock_offset_s`; grows tick by tick while no newer sample arrives. NaN where
        either is unknown (MavsdkLink)."""
        ms = self.telemetry.position_time_boot_ms
        off = self.vehicle_clock_offset_s()
        if ms < 0 or off != off:
            return float("nan")
        return now_s - (ms * 1e-3 - off)

    def heartbeat_age_s(self, now_s: float) -> float:
        hb = self.telemetry.heartbeat_t_s
        return float("inf") if hb != hb else now_s - hb

    def gnss_time_s(self, now_s: float) -> float:
        """Shared swarm clock (UNIX seconds): the last SYSTEM_TIME extrapolated with the local
        clock to now_s; NaN until one has arrived."""
        t = self.telemetry
        if t.gnss_time_us <= 0 or t.gnss_time_rx_t_s != t.gnss_time_rx_t_s:
            return float("nan")
        return t.gnss_time_us * 1e-6 + (now_s - t.gnss_time_rx_t_s)

    def foreign_sources(self) -> list[ForeignSource]:
        """Sources other than this link seen commanding the autopilot, oldest first (the flight
        stack warns about them). Empty where the implementation cannot see them (MAVSDK)."""
        return []

    def close(self) -> None:
        """Release sockets/threads."""
