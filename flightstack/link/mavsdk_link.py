"""AutopilotLink on MAVSDK 4.x (the native ctypes binding) - for a real PX4, in real time.

MAVSDK runs its own I/O and callback threads. This class keeps the non-blocking contract of
`AutopilotLink` on top of it:
- connecting (add connection, wait for autopilot `sysid`, plugins, subscriptions, stream rates)
  happens in a worker thread started by the constructor;
- commands use MAVSDK's `*_async` calls; their result callbacks (MAVSDK's thread) only queue the
  outcome, which `poll` writes into the PendingCommand - as with the pymavlink link, results
  and telemetry change only inside `poll`;
- telemetry callbacks store the newest NED sample under a lock; `poll` converts it to ENU with
  `protocol.frames`.
MAVSDK handles COMMAND_ACK matching, IN_PROGRESS and retries itself; its TIMEOUT result maps to
`PendingCommand.timed_out`.
"""
from __future__ import annotations

import math
import queue
from collections import deque
import threading
import time
from typing import Callable, Optional

import numpy as np
from pymavlink.dialects.v20 import common as M

from protocol import frames
from protocol.mav_enums import MavLandedState, MavResult

from .base import AutopilotLink, LinkTelemetry, PendingCommand
from .convert import imu_acceleration_enu, normalised_quat

# The MAV_CMD behind each command (PendingCommand.command_id; MAVSDK sends it)
MAV_CMD = {"arm": M.MAV_CMD_COMPONENT_ARM_DISARM, "disarm": M.MAV_CMD_COMPONENT_ARM_DISARM,
           "takeoff": M.MAV_CMD_NAV_TAKEOFF, "land": M.MAV_CMD_NAV_LAND, "hold": M.MAV_CMD_DO_SET_MODE,
           "offboard": M.MAV_CMD_DO_SET_MODE, "gripper_release": M.MAV_CMD_DO_GRIPPER,
           "gripper_grab": M.MAV_CMD_DO_GRIPPER}

# MAVSDK result enum names -> MAV_RESULT (None: timed out; others: FAILED). Names are shared by
# the plugins' Result enums (ActionResult, OffboardResult, GripperResult, ...).
_RESULT_BY_NAME = {"SUCCESS": MavResult.ACCEPTED, "BUSY": MavResult.TEMPORARILY_REJECTED,
                   "COMMAND_DENIED": MavResult.DENIED, "COMMAND_DENIED_LANDED_STATE_UNKNOWN": MavResult.DENIED,
                   "COMMAND_DENIED_NOT_LANDED": MavResult.DENIED, "UNSUPPORTED": MavResult.UNSUPPORTED,
                   "TIMEOUT": None}
# MAVSDK telemetry.LandedState names -> MAV_LANDED_STATE
_LANDED_BY_NAME = {"UNKNOWN": MavLandedState.UNDEFINED, "ON_GROUND": MavLandedState.ON_GROUND,
                   "IN_AIR": MavLandedState.IN_AIR, "TAKING_OFF": MavLandedState.TAKEOFF,
                   "LANDING": MavLandedState.LANDING}
# Telemetry topics this link reads, whose rates `rates_hz` may set (Telemetry.set_rate_<topic>_async)
RATE_TOPICS = ("position_velocity_ned", "attitude_quaternion", "imu", "unix_epoch_time", "landed_state")


class MavsdkLink(AutopilotLink):
    """Robot `sysid`'s link through MAVSDK; `url` is a MAVSDK connection URL
    (udpin://0.0.0.0:14540, udpout://host:port, tcpout://host:port, serial:///dev/ttyUSB0:57600)."""

    def __init__(self, url: str, sysid: int, *, connect_timeout_s: float = 10.0,
                 own_sysid: Optional[int] = None, own_compid: int = 191, rates_hz: Optional[dict] = None):
        from mavsdk import Configuration, Mavsdk        # loaded only when a MAVSDK link is opened
        self.url = url
        self.target_sysid = int(sysid)
        self.connect_timeout_s = float(connect_timeout_s)
        self.rates_hz = {"position_velocity_ned": 50.0, "attitude_quaternion": 50.0, "imu": 50.0,
                         "unix_epoch_time": 5.0, "landed_state": 5.0, **(rates_hz or {})}
        unknown = set(self.rates_hz) - set(RATE_TOPICS)
        if unknown:
            raise ValueError(f"rates_hz: unknown telemetry topics {sorted(unknown)}; this link reads {RATE_TOPICS}")
        self.telemetry = LinkTelemetry()
        self.error: Optional[str] = None               # why connecting failed, if it did
        self.rate_results: dict[str, str] = {}         # telemetry topic -> MAVSDK result of set_rate
        self.status_texts: deque = deque(maxlen=64)    # (now_s, severity name, text), as PymavlinkLink
        self._texts: "queue.Queue[tuple[str, str]]" = queue.Queue()
        self._lock = threading.Lock()
        self._latest: dict[str, object] = {}           # newest sample per telemetry topic (NED)
        self._results: "queue.Queue[tuple[PendingCommand, Optional[int], str]]" = queue.Queue()
        self._ready = threading.Event()
        self._closed = False
        self._system_connected = False
        self._ned_frd_q = np.array([1.0, 0.0, 0.0, 0.0])
        self._yaw_ned_deg = 0.0
        self._config = Configuration.create_manual(int(own_sysid if own_sysid is not None else sysid),
                                                   int(own_compid), True)
        self._mavsdk = Mavsdk(self._config)
        self._worker = threading.Thread(target=self._connect, name=f"mavsdk-link-{sysid}", daemon=True)
        self._worker.start()

    # ---- connecting (worker thread) -------------------------------------------------------
    def _connect(self) -> None:
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.gripper import Gripper
        from mavsdk.plugins.offboard import Offboard
        from mavsdk.plugins.telemetry import Telemetry
        try:
            result = self._mavsdk.add_any_connection(self.url)
            if int(result) != 0:
                raise RuntimeError(f"MAVSDK connection {self.url!r} failed: {result.name}")
            deadline = time.monotonic() + self.connect_timeout_s
            system = None
            while system is None and not self._closed:
                for s in self._mavsdk.get_systems():
                    if s.get_system_id() == self.target_sysid and s.has_autopilot():
                        system = s
                        break
                    s.destroy()
                if system is None:
                    if time.monotonic() > deadline:
                        raise TimeoutError(f"no autopilot with system id {self.target_sysid} on {self.url} "
                                           f"within {self.connect_timeout_s} s")
                    time.sleep(0.02)
            if self._closed:
                return
            self._system = system
            self._action, self._offboard = Action(system), Offboard(system)
            self._telem, self._gripper = Telemetry(system), Gripper(system)
            self._subscribe()
            self._ready.set()
            t = self._telem
            set_rate = {"position_velocity_ned": t.set_rate_position_velocity_ned_async,
                        "attitude_quaternion": t.set_rate_attitude_quaternion_async, "imu": t.set_rate_imu_async,
                        "unix_epoch_time": t.set_rate_unix_epoch_time_async,
                        "landed_state": t.set_rate_landed_state_async}
            for topic, hz in self.rates_hz.items():    # async: close() never waits on these
                def done(result, _user=None, topic=topic):
                    self.rate_results[topic] = result.name      # a TelemetryResult
                set_rate[topic](float(hz), done)
        except Exception as exc:                      # reported via .error / telemetry staying empty
            self.error = str(exc)

    def _store(self, key: str) -> Callable:
        def cb(data, _user=None):
            with self._lock:
                self._latest[key] = data
        return cb

    def _subscribe(self) -> None:
        t = self._telem
        for topic, subscribe in (("position_velocity_ned", t.subscribe_position_velocity_ned),
                                 ("attitude_quaternion", t.subscribe_attitude_quaternion), ("imu", t.subscribe_imu),
                                 ("armed", t.subscribe_armed), ("flight_mode", t.subscribe_flight_mode),
                                 ("landed_state", t.subscribe_landed_state), ("health", t.subscribe_health),
                                 ("home", t.subscribe_home), ("unix_epoch_time", t.subscribe_unix_epoch_time)):
            subscribe(self._store(topic))
        t.subscribe_status_text(lambda st, _u=None: self._texts.put((st.type.name, st.text)))
        self._system.subscribe_is_connected(self._store("connected"))
        with self._lock:
            self._latest["connected"] = self._system.is_connected()

    # ---- poll --------------------------------------------------------------------------------
    def poll(self, now_s: float) -> None:
        while True:
            try:
                pc, result, name = self._results.get_nowait()
            except queue.Empty:
                break
            pc.done = True
            pc.result = result
            pc.timed_out = name == "TIMEOUT"
            if result != MavResult.ACCEPTED:
                pc.error = name
        while not self._texts.empty():
            severity, text = self._texts.get_nowait()
            self.status_texts.append((now_s, severity, text))
        with self._lock:
            latest, self._latest = self._latest, {}
        if not latest:
            return
        t = self.telemetry
        t.t_s = now_s
        try:
            self._apply(now_s, latest)
        except (ValueError, TypeError, AttributeError):
            pass                                       # a malformed sample is dropped, never raised
        # No HEARTBEAT callback in MAVSDK: fresh samples while MAVSDK calls the system connected
        # stand in for it (armed/flight_mode are re-published on every heartbeat), so a silent
        # autopilot shows within a poll or two, not after MAVSDK's own 3 s timeout.
        if self._system_connected:
            t.heartbeat_t_s = now_s

    def _apply(self, now_s: float, latest: dict) -> None:
        t = self.telemetry
        if "connected" in latest:
            self._system_connected = bool(latest["connected"])
        if (pv := latest.get("position_velocity_ned")) is not None:
            p, v = pv.position, pv.velocity
            t.position_m = frames.ned_to_enu([p.north_m, p.east_m, p.down_m])
            t.velocity_m_s = frames.ned_to_enu([v.north_m_s, v.east_m_s, v.down_m_s])
        if (q := latest.get("attitude_quaternion")) is not None:
            self._ned_frd_q = normalised_quat([q.w, q.x, q.y, q.z])
            t.quaternion_wxyz = frames.quat_ned_frd_to_enu_flu(self._ned_frd_q)
            w, x, y, z = self._ned_frd_q
            self._yaw_ned_deg = math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
        if (imu := latest.get("imu")) is not None:
            a = imu.acceleration_frd
            t.acceleration_m_s2 = imu_acceleration_enu(self._ned_frd_q, [a.forward_m_s2, a.right_m_s2, a.down_m_s2])
        if "armed" in latest:
            t.armed = bool(latest["armed"])
        if (fm := latest.get("flight_mode")) is not None:
            t.mode = fm.name
        if (ls := latest.get("landed_state")) is not None:
            t.landed = _LANDED_BY_NAME.get(ls.name, MavLandedState.UNDEFINED).name
        if (h := latest.get("health")) is not None:
            t.armable = bool(h.is_armable)
        if (home := latest.get("home")) is not None and math.isfinite(home.latitude_deg):
            t.home_geodetic = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
        if (us := latest.get("unix_epoch_time")) is not None and int(us) > 0:
            t.gnss_time_us = int(us)
            t.gnss_time_rx_t_s = now_s

    # ---- commands ----------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._ready.is_set() and self._system_connected

    def _run(self, now_s: float, name: str, start: Callable[[Callable], None]) -> PendingCommand:
        pc = PendingCommand(name=name, sent_t_s=now_s, command_id=MAV_CMD.get(name, 0), attempts=1)
        if self._closed or not self._ready.is_set():
            pc.done, pc.attempts = True, 0
            pc.error = "link closed" if self._closed else (self.error or "not connected yet")
            return pc

        def on_result(result, _user=None):
            rname = result.name                        # the plugin's Result enum
            self._results.put((pc, _RESULT_BY_NAME.get(rname, MavResult.FAILED), rname))
        try:
            start(on_result)
        except Exception as exc:
            pc.done, pc.error = True, f"MAVSDK call failed: {exc}"
        return pc

    def command_arm(self, now_s: float, arm: bool = True, force: bool = False) -> PendingCommand:
        def start(cb):
            a = self._action
            if arm:
                (a.arm_force_async if force else a.arm_async)(cb)
            else:                                      # MAVSDK's kill = force disarm (21196)
                (a.kill_async if force else a.disarm_async)(cb)
        return self._run(now_s, "arm" if arm else "disarm", start)

    def command_takeoff(self, now_s: float, altitude_m: Optional[float] = None) -> PendingCommand:
        """PX4 takeoff to MIS_TAKEOFF_ALT; with altitude_m, MIS_TAKEOFF_ALT is set first (MAVSDK's
        takeoff carries no altitude)."""
        if altitude_m is None or not math.isfinite(float(altitude_m)):
            return self._run(now_s, "takeoff", lambda cb: self._action.takeoff_async(cb))

        def start(cb):
            def after_param(result, _user=None):
                if result.name != "SUCCESS":
                    cb(result)
                else:
                    self._action.takeoff_async(cb)
            self._action.set_takeoff_altitude_async(float(altitude_m), after_param)
        return self._run(now_s, "takeoff", start)

    def command_land(self, now_s: float) -> PendingCommand:
        return self._run(now_s, "land", lambda cb: self._action.land_async(cb))

    def command_hold(self, now_s: float) -> PendingCommand:
        return self._run(now_s, "hold", lambda cb: self._action.hold_async(cb))

    def command_offboard(self, now_s: float) -> PendingCommand:
        return self._run(now_s, "offboard", lambda cb: self._offboard.start_async(cb))

    def command_gripper(self, now_s: float, release: bool = True) -> PendingCommand:
        if release:
            return self._run(now_s, "gripper_release", lambda cb: self._gripper.release_async(1, cb))
        return self._run(now_s, "gripper_grab", lambda cb: self._gripper.grab_async(1, cb))

    def send_setpoint(self, now_s: float, *, position_m=None, velocity_m_s=None, acceleration_m_s2=None,
                      yaw_rad: Optional[float] = None, yaw_rate_rad_s: Optional[float] = None) -> None:
        """Acceleration only -> Offboard.set_acceleration_ned (type_mask 3135); anything else ->
        set_position_velocity_acceleration_ned with NaN for unset components (PX4: NaN = not
        controlled) and yaw = yaw_rad or the current heading. MAVSDK re-sends it at 20 Hz."""
        if yaw_rate_rad_s is not None and math.isfinite(float(yaw_rate_rad_s)):
            raise ValueError("MAVSDK's NED offboard setpoints carry no yaw rate")
        if not self._ready.is_set() or self._closed:
            return
        from mavsdk.plugins.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw

        def ned(vec):
            if vec is None:
                return np.full(3, np.nan)
            return frames.enu_to_ned(np.array([np.nan if x is None else float(x) for x in vec]))
        p, v, a = ned(position_m), ned(velocity_m_s), ned(acceleration_m_s2)
        acc = AccelerationNed(*(0.0 if not math.isfinite(x) else float(x) for x in a))
        try:
            if position_m is None and velocity_m_s is None and (yaw_rad is None or not math.isfinite(yaw_rad)):
                self._offboard.set_acceleration_ned(acc)
                return
            yaw_deg = (math.degrees(frames.yaw_enu_to_ned(float(yaw_rad)))
                       if yaw_rad is not None and math.isfinite(float(yaw_rad)) else self._yaw_ned_deg)
            acc = AccelerationNed(*map(float, a))
            self._offboard.set_position_velocity_acceleration_ned(
                PositionNedYaw(*map(float, p), yaw_deg), VelocityNedYaw(*map(float, v), yaw_deg), acc)
        except Exception:                              # a rejected setpoint must not kill the loop
            pass

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._worker.join(timeout=self.connect_timeout_s + 1.0)
        try:
            self._mavsdk.destroy()
        finally:
            self._config.destroy()
