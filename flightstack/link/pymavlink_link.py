"""AutopilotLink over plain MAVLink 2, encoded/decoded with pymavlink's MAVLink class.

Runs over any `ByteTransport` (memory for lockstep, UDP, serial), entirely inside `poll` /
the command calls: no threads, no wall clock (the caller's `now_s` drives heartbeats, ack
timeouts and stream requests), so a lockstep run is deterministic.
"""
from __future__ import annotations

import math
import time
from collections import deque
from typing import Optional

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from protocol import frames, px4_modes, wire
from protocol.constants import MAVLINK_SIGNING_EPOCH_UNIX_S
from protocol.frames import ENU_NED, apply_axes
from protocol.mav_enums import ARM_FORCE_MAGIC, landed_state_name
from protocol.offboard import ACCELERATION_BITS, IGNORE_YAW, IGNORE_YAW_RATE, POSITION_BITS, VELOCITY_BITS
from protocol.signing import SigningStreams, VerifiedMAVLink
from protocol.transport import ByteTransport

from .base import AutopilotLink, ForeignSource, LinkTelemetry, PendingCommand
from .commands import CommandSender
from .convert import imu_acceleration_enu, unit_quat

M = mavlink2

# Streams requested on connect (SET_MESSAGE_INTERVAL), Hz; 0 turns off a stream of PX4's onboard
# profile that this link never reads (the autopilot then spends nothing on it).
DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 10.0,          # acceleration_m_s2: diagnostics, not a control input
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 5.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 0.0,              # Euler angles: ATTITUDE_QUATERNION carries the same
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.0,   # geodetic: the stack flies in local ENU
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 0.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 0.0,
}

# Telemetry decoded (newest sample per poll, in this order) and messages acted on one by one;
# everything else the autopilot streams is CRC-checked and counted but never decoded.
_TELEMETRY = (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
              M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
              M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_HOME_POSITION,
              M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
_EVENTS = (M.MAVLINK_MSG_ID_COMMAND_ACK, M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_STATUSTEXT,
           M.MAVLINK_MSG_ID_TIMESYNC)
_TELEMETRY_SET = frozenset(_TELEMETRY)
_LPN_ID, _ATTQ_ID = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
# what another source sends to command a vehicle (seen on this link: a shared radio or UDP port)
_COMMANDING = frozenset((M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT, M.MAVLINK_MSG_ID_SET_MODE,
                         M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_PARAM_SET))


def _field_slice(cls, first: str, last: str) -> slice:
    """Fields first..last of `cls` in a `wire.unpack` tuple (wire order)."""
    names = cls.ordered_fieldnames
    return slice(names.index(first), names.index(last) + 1)


_LPN_XYZ = _field_slice(M.MAVLink_local_position_ned_message, "x", "vz")
_ATTQ_Q = _field_slice(M.MAVLink_attitude_quaternion_message, "q1", "q4")
_LPN_T = _field_slice(M.MAVLink_local_position_ned_message, "time_boot_ms", "time_boot_ms").start
_ATTQ_T = _field_slice(M.MAVLink_attitude_quaternion_message, "time_boot_ms", "time_boot_ms").start
SYNC_SAMPLES = 8           # TIMESYNC replies kept for the clock offset (the fastest round trip wins)
STALE_WINDOW_MS = 10_000   # a sample up to this much older than the newest applied was reordered on the link
_SETPOINT = wire.Packer(M.MAVLink_set_position_target_local_ned_message)
_COMMAND_LONG = wire.Packer(M.MAVLink_command_long_message)
_HEARTBEAT = wire.Packer(M.MAVLink_heartbeat_message)


_NAN3 = [math.nan] * 3
_GROUP_BITS = tuple((bits, bits[0] | bits[1] | bits[2]) for bits in (POSITION_BITS, VELOCITY_BITS, ACCELERATION_BITS))
_NED_NAN3 = apply_axes(ENU_NED, _NAN3)      # a field not given (NaN, signs as the axis map makes them)


def _ned_flat_mask(position_m, velocity_m_s, acceleration_m_s2, yaw_rad, yaw_rate_rad_s) -> tuple[list, int]:
    """The 9 NED floats of an ENU setpoint (protocol.frames' axis map on plain floats, NaN where
    not given) and its type_mask: a bit for every one of them that is not finite, and for a
    missing or non-finite yaw / yaw rate."""
    out, mask = [], 0
    for vec, (bits, group) in zip((position_m, velocity_m_s, acceleration_m_s2), _GROUP_BITS):
        if vec is None:
            out += _NED_NAN3
            mask |= group
            continue
        ned = apply_axes(ENU_NED, [math.nan if x is None else float(x)
                                   for x in (vec.tolist() if type(vec) is np.ndarray else vec)])
        for bit, v in zip(bits, ned):
            if not math.isfinite(v):
                mask |= bit
        out += ned
    if yaw_rad is None or not math.isfinite(float(yaw_rad)):
        mask |= IGNORE_YAW
    if yaw_rate_rad_s is None or not math.isfinite(float(yaw_rate_rad_s)):
        mask |= IGNORE_YAW_RATE
    return out, mask


def setpoint_type_mask(position_m=None, velocity_m_s=None, acceleration_m_s2=None,
                       yaw_rad=None, yaw_rate_rad_s=None) -> int:
    """PX4 type_mask for an ENU setpoint: a bit is set for every NED field that ends up None/NaN.
    Acceleration only -> 3135; position + velocity + acceleration + yaw -> 2048."""
    return _ned_flat_mask(position_m, velocity_m_s, acceleration_m_s2, yaw_rad, yaw_rate_rad_s)[1]


class PymavlinkLink(AutopilotLink):
    """One companion's MAVLink connection to autopilot `target_sysid` (component 1)."""

    def __init__(self, transport: ByteTransport, target_sysid: int, *, own_sysid: Optional[int] = None,
                 own_compid: int = M.MAV_COMP_ID_ONBOARD_COMPUTER, target_compid: int = M.MAV_COMP_ID_AUTOPILOT1,
                 mav_type: int = M.MAV_TYPE_ONBOARD_CONTROLLER, rates_hz: Optional[dict] = None,
                 command_timeout_s: float = 0.5, command_retries: int = 3, in_progress_timeout_s: float = 3.0,
                 signing_key: Optional[bytes] = None, signing_link_id: int = 0,
                 signing_timestamp: Optional[int] = None, heartbeat_period_s: float = 1.0,
                 reconnect_after_s: float = 3.0, timesync_period_s: float = 1.0):
        self.transport = transport
        self.target_sysid = int(target_sysid)
        self.target_compid = int(target_compid)
        self.mav = VerifiedMAVLink(transport, srcSystem=int(own_sysid if own_sysid is not None else target_sysid),
                                   srcComponent=int(own_compid))
        self.mav.robust_parsing = True          # bad bytes become MAVLink_bad_data, never exceptions
        self.mav_type = int(mav_type)
        self.rates_hz = dict(DEFAULT_RATES_HZ if rates_hz is None else rates_hz)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self.reconnect_after_s = float(reconnect_after_s)   # heartbeat silence that counts as lost
        self.reconnects = 0
        self.telemetry = LinkTelemetry()
        self.commands = CommandSender(self._send_command_long, timeout_s=command_timeout_s,
                                      retries=command_retries, in_progress_timeout_s=in_progress_timeout_s)
        self.stream_requests: list[PendingCommand] = []   # SET_MESSAGE_INTERVAL / REQUEST_MESSAGE
        self.stats = {"messages": 0, "bad_packets": 0, "foreign_messages": 0, "read_errors": 0,
                      "write_errors": 0, "setpoints_sent": 0}
        self.last_type_mask: Optional[int] = None
        self.timesync_period_s = float(timesync_period_s)   # TIMESYNC requests (0: none): the round trip
        self._timesync_sent: dict[int, float] = {}           # ts1 (ns) -> local send time, awaiting replies
        self._last_timesync_s = -math.inf
        self._sync: deque = deque(maxlen=SYNC_SAMPLES)        # (round trip s, vehicle - local clock s)
        self._newest_ms: dict[int, int] = {}               # own-state telemetry: newest time_boot_ms applied
        self.stale_samples = 0                             # own-state samples dropped as older than applied ones
        self.status_texts: deque = deque(maxlen=64)        # (now_s, severity, text), severity e.g. "WARNING"
        self._ned_frd_q = [1.0, 0.0, 0.0, 0.0]            # latest attitude as sent (NED/FRD), floats
        self._last_hb_sent_s = -math.inf
        self._t0_s: Optional[float] = None
        self._connected = False
        self._closed = False
        self._foreign: dict[tuple[int, int], ForeignSource] = {}
        self.signing: Optional[SigningStreams] = None
        if signing_key is not None:
            self._setup_signing(signing_key, signing_link_id, signing_timestamp)

    # ---- signing -------------------------------------------------------------------------
    def _setup_signing(self, key: bytes, link_id: int, timestamp: Optional[int]) -> None:
        if len(key) != 32:
            raise ValueError("MAVLink 2 signing key must be 32 bytes, got %d" % len(key))
        if timestamp is None:                  # 10 us units since 2015-01-01 (MAVLink spec)
            timestamp = int(max(time.time() - MAVLINK_SIGNING_EPOCH_UNIX_S, 0) * 1e5)
        # signature verified before the replay state (protocol.signing); unsigned or badly
        # signed messages are rejected, the vehicle's heartbeat included
        self.signing = SigningStreams(bytes(key), int(timestamp))
        self.mav.signing.timestamp = int(timestamp)
        self.mav.use_signing(self.signing, int(link_id), None)

    # ---- sending ---------------------------------------------------------------------------
    def _time_boot_ms(self, now_s: float) -> int:
        if self._t0_s is None:
            self._t0_s = now_s
        return int(max(now_s - self._t0_s, 0.0) * 1000) & 0xFFFFFFFF

    def _send(self, msg) -> None:
        if self._closed:
            return
        try:
            self.mav.send(msg)
        except Exception:                      # a dead socket must not take the flight stack down
            self.stats["write_errors"] += 1

    def _send_fast(self, packer: wire.Packer, *fields) -> None:
        """`_send(packer.cls(*fields))`, packed without pymavlink's per-byte CRC loop."""
        if self._closed:
            return
        try:
            packer.send(self.mav, fields)
        except Exception:
            self.stats["write_errors"] += 1

    def _send_command_long(self, command_id: int, params: tuple, confirmation: int) -> None:
        self._send_fast(_COMMAND_LONG, self.target_sysid, self.target_compid, command_id,
                        min(confirmation, 255), *(float(p) for p in params))

    def _send_heartbeat(self, now_s: float) -> None:
        self._send_fast(_HEARTBEAT, self.mav_type, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3)
        self._last_hb_sent_s = now_s

    def _send_timesync(self, now_s: float) -> None:
        """A TIMESYNC request (tc1 = 0, ts1 = our clock in ns); its echo measures the round trip
        all flight long (commands only measure it when there are commands)."""
        ts1 = int(round(now_s * 1e9))
        self._timesync_sent[ts1] = now_s
        while len(self._timesync_sent) > 8:               # unanswered ones: lost on the link
            del self._timesync_sent[next(iter(self._timesync_sent))]
        self._last_timesync_s = now_s
        self._send(self.mav.timesync_encode(0, ts1))

    def _request_streams(self, now_s: float) -> None:
        for msg_id, hz in self.rates_hz.items():
            interval_us = -1 if hz <= 0 else int(round(1e6 / hz))
            self.stream_requests.append(self.commands.submit(
                now_s, "set_message_interval", M.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us, 0, 0, 0, 0, 0)))
        self.stream_requests.append(self.commands.submit(
            now_s, "request_home", M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)))

    # ---- receiving -------------------------------------------------------------------------
    def round_trip_s(self) -> float:
        return self.commands.rtt_s

    def vehicle_clock_offset_s(self) -> float:
        return min(self._sync)[1] if self._sync else math.nan

    def poll(self, now_s: float) -> None:
        if self._closed:
            return
        try:
            data = self.transport.read()
        except Exception:
            data = b""
            self.stats["read_errors"] += 1
        if data:
            self._receive(now_s, data)
        self.commands.update(now_s)
        if now_s - self._last_hb_sent_s >= self.heartbeat_period_s:
            self._send_heartbeat(now_s)
        if self.timesync_period_s > 0 and now_s - self._last_timesync_s >= self.timesync_period_s:
            self._send_timesync(now_s)

    def _receive(self, now_s: float, data: bytes) -> None:
        """Act on the events in `data` one by one; decode only the newest sample of each
        telemetry type (in `_TELEMETRY` order)."""
        try:
            msgs = wire.parse(self.mav, data)
        except Exception:                  # robust_parsing should prevent this; belt and braces
            msgs = []
            self.stats["bad_packets"] += 1
            self.mav.buf, self.mav.buf_index = bytearray(), 0
        latest = {}                        # telemetry: only the newest of each type matters
        target = (self.target_sysid, self.target_compid)
        n_ours = 0
        stats = self.stats
        try:
            for m in msgs:
                if type(m) is wire.Frame:      # checked by the fast scanner, not decoded yet
                    mid, src_sys, src_comp, _, _ = m
                else:
                    mid, src_sys, src_comp = m.get_msgId(), m.get_srcSystem(), m.get_srcComponent()
                if mid < 0:                    # MAVLink_bad_data / unknown
                    stats["bad_packets"] += 1
                    continue
                if (src_sys, src_comp) != target:
                    stats["foreign_messages"] += 1
                    if mid in _COMMANDING:
                        self._on_foreign_command(now_s, data, m, src_sys, src_comp)
                    continue
                n_ours += 1
                if mid in _TELEMETRY_SET:
                    latest[mid] = m
                elif mid in _EVENTS:
                    self._on_event(now_s, mid, wire.decode(data, m) if type(m) is wire.Frame else m)
        finally:
            if n_ours:
                stats["messages"] += n_ours
                self.telemetry.t_s = now_s
        if latest:
            for mid in _TELEMETRY:
                m = latest.get(mid)
                if m is not None:
                    try:
                        if type(m) is wire.Frame:
                            if mid == _LPN_ID:        # the two 50 Hz streams: straight from the fields
                                f = wire.unpack(data, m)
                                if self._fresh(mid, f[_LPN_T]):
                                    self._on_local_position(f[_LPN_XYZ], f[_LPN_T])
                                continue
                            if mid == _ATTQ_ID:
                                f = wire.unpack(data, m)
                                if self._fresh(mid, f[_ATTQ_T]):
                                    self._on_attitude(f[_ATTQ_Q])
                                continue
                            m = wire.decode(data, m)
                        self._decode_telemetry(now_s, mid, m)
                    except (ValueError, TypeError, OverflowError):
                        stats["bad_packets"] += 1

    def _on_event(self, now_s: float, mid: int, m) -> None:
        if mid == M.MAVLINK_MSG_ID_COMMAND_ACK:
            self._on_ack(now_s, m)
        elif mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            self._on_heartbeat(now_s, m)
        elif mid == M.MAVLINK_MSG_ID_TIMESYNC:
            sent = self._timesync_sent.pop(m.ts1, None) if m.tc1 != 0 else None
            if sent is not None:                          # our request answered
                self.commands.note_round_trip(now_s - sent)
                # NTP's estimate: the vehicle stamped tc1 half way through the round trip; the
                # fastest recent exchange has the least queueing and jitter in it
                self._sync.append((now_s - sent, m.tc1 * 1e-9 - 0.5 * (sent + now_s)))
        else:                              # STATUSTEXT
            text = m.text if isinstance(m.text, str) else bytes(m.text).decode("ascii", "replace")
            sev = M.enums["MAV_SEVERITY"].get(m.severity)
            sev = sev.name[len("MAV_SEVERITY_"):] if sev is not None else str(m.severity)
            self.status_texts.append((now_s, sev, text.rstrip("\x00")))

    def _on_ack(self, now_s: float, m) -> None:
        """COMMAND_ACK (its MAVLink 2 extensions target_system/target_component/progress are 0
        when the sender left them out: pymavlink and wire.decode restore truncated fields)."""
        if m.target_system not in (0, self.mav.srcSystem) or m.target_component not in (0, self.mav.srcComponent):
            # somebody else's ack: the autopilot answered a command from another source
            self._note_foreign(now_s, m.target_system, m.target_component, "ack")
            return
        self.commands.on_ack(now_s, m.command, m.result, m.progress)

    def _on_foreign_command(self, now_s: float, data: bytes, m, src_sys: int, src_comp: int) -> None:
        """A command or setpoint from another source on this link: noted if it is for our autopilot."""
        msg = wire.decode(data, m) if type(m) is wire.Frame else m     # every _COMMANDING type has target_system
        if msg.target_system in (0, self.target_sysid):
            self._note_foreign(now_s, src_sys, src_comp, "command")

    def _note_foreign(self, now_s: float, sysid: int, compid: int, evidence: str) -> None:
        key = (int(sysid), int(compid))
        f = self._foreign.get(key)
        if f is None:
            f = self._foreign[key] = ForeignSource(key[0], key[1], now_s, now_s, 0, evidence)
        f.last_t_s, f.count, f.evidence = now_s, f.count + 1, evidence

    def foreign_sources(self) -> list[ForeignSource]:
        return sorted(self._foreign.values(), key=lambda f: (f.first_t_s, f.sysid, f.compid))

    def _on_heartbeat(self, now_s: float, m) -> None:
        if m.autopilot == M.MAV_AUTOPILOT_INVALID:
            return                             # a GCS/companion with the autopilot's ids; not ours
        t = self.telemetry
        # first contact, or back after a silence (autopilot reboot, radio loss): (re)request streams,
        # since a rebooted PX4 has forgotten our SET_MESSAGE_INTERVALs
        lost = t.heartbeat_t_s == t.heartbeat_t_s and now_s - t.heartbeat_t_s > self.reconnect_after_s
        t.heartbeat_t_s = now_s
        t.armed = bool(m.base_mode & px4_modes.MAV_MODE_FLAG_SAFETY_ARMED)
        t.mode = px4_modes.decode_mode(m.base_mode, m.custom_mode)
        if not self._connected or lost:
            self._connected = True
            self.reconnects += int(lost)
            self._request_streams(now_s)

    def _fresh(self, mid: int, time_boot_ms: int) -> bool:
        """False for an own-state sample older than one already applied (reordered or duplicated
        late on the link: it would move our state back in time); much older (more than
        STALE_WINDOW_MS: the autopilot rebooted) starts afresh. Counted in `stale_samples`."""
        last = self._newest_ms.get(mid)
        if last is not None and 0 < last - time_boot_ms <= STALE_WINDOW_MS:
            self.stale_samples += 1
            return False
        self._newest_ms[mid] = time_boot_ms
        return True

    def _on_local_position(self, v, time_boot_ms: int) -> None:
        """LOCAL_POSITION_NED's x, y, z, vx, vy, vz -> ENU position and velocity (and its stamp)."""
        t = self.telemetry
        t.position_time_boot_ms = int(time_boot_ms)
        t.position_m = np.array(apply_axes(ENU_NED, (float(v[0]), float(v[1]), float(v[2]))))
        t.velocity_m_s = np.array(apply_axes(ENU_NED, (float(v[3]), float(v[4]), float(v[5]))))

    def _on_attitude(self, q) -> None:
        """ATTITUDE_QUATERNION's q1..q4 (FRD body in NED) -> ENU/FLU attitude."""
        self._ned_frd_q = q = unit_quat(*q)   # floats: protocol.frames' float path
        self.telemetry.quaternion_wxyz = np.array(frames.quat_ned_frd_to_enu_flu_floats(*q))

    def _decode_telemetry(self, now_s: float, mid: int, m) -> None:
        t = self.telemetry
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            if self._fresh(mid, m.time_boot_ms):
                self._on_local_position((m.x, m.y, m.z, m.vx, m.vy, m.vz), m.time_boot_ms)
        elif mid == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            if self._fresh(mid, m.time_boot_ms):
                self._on_attitude((m.q1, m.q2, m.q3, m.q4))
        elif mid == M.MAVLINK_MSG_ID_HIGHRES_IMU:
            t.acceleration_m_s2 = imu_acceleration_enu(self._ned_frd_q, [m.xacc, m.yacc, m.zacc])
        elif mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            t.landed = landed_state_name(m.landed_state)
        elif mid == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            if m.time_unix_usec > 0:
                t.gnss_time_us = int(m.time_unix_usec)
                t.gnss_time_rx_t_s = now_s
        elif mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            t.armable = bool(m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
        elif mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            t.home_geodetic = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
        elif mid == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            t.ekf_origin_geodetic = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
            t.ekf_origin_rx_t_s = now_s

    # ---- commands --------------------------------------------------------------------------
    def _command(self, now_s: float, name: str, command_id: int, params) -> PendingCommand:
        if self._closed:
            return PendingCommand(name=name, sent_t_s=now_s, done=True, command_id=command_id, error="link closed")
        return self.commands.submit(now_s, name, command_id, params)

    def request_ekf_origin(self, now_s: float) -> PendingCommand:
        """MAV_CMD_REQUEST_MESSAGE(GPS_GLOBAL_ORIGIN): PX4 answers with its current origin, or
        DENIED while EKF2 has none."""
        return self._command(now_s, "request_ekf_origin", M.MAV_CMD_REQUEST_MESSAGE,
                             (M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0))

    def set_ekf_origin(self, now_s: float, lat_deg: float, lon_deg: float, alt_m: float) -> bool:
        """SET_GPS_GLOBAL_ORIGIN to the target system (PX4 obeys only its own id there, and
        answers with GPS_GLOBAL_ORIGIN at once: the origin before EKF2 has moved it)."""
        if self._closed:
            return False
        self._send(self.mav.set_gps_global_origin_encode(
            self.target_sysid, int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), int(round(alt_m * 1e3)), 0))
        return True

    def command_arm(self, now_s: float, arm: bool = True, force: bool = False) -> PendingCommand:
        return self._command(now_s, "arm" if arm else "disarm", M.MAV_CMD_COMPONENT_ARM_DISARM,
                             (1.0 if arm else 0.0, ARM_FORCE_MAGIC if force else 0.0, 0, 0, 0, 0, 0))

    def command_takeoff(self, now_s: float, altitude_m: Optional[float] = None) -> PendingCommand:
        """NAV_TAKEOFF, PX4 semantics: param7 is AMSL (home altitude + altitude_m); NaN lets PX4
        climb to MIS_TAKEOFF_ALT; lat/lon/yaw NaN = here, current heading."""
        if altitude_m is None or not math.isfinite(float(altitude_m)):
            alt_amsl = float("nan")
        elif self.telemetry.home_geodetic is None:
            return PendingCommand(name="takeoff", sent_t_s=now_s, done=True, command_id=M.MAV_CMD_NAV_TAKEOFF,
                                  error="HOME_POSITION not received yet: cannot turn a relative altitude into AMSL")
        else:
            alt_amsl = self.telemetry.home_geodetic[2] + float(altitude_m)
        nan = float("nan")
        return self._command(now_s, "takeoff", M.MAV_CMD_NAV_TAKEOFF, (nan, 0, 0, nan, nan, nan, alt_amsl))

    def command_land(self, now_s: float) -> PendingCommand:
        nan = float("nan")
        return self._command(now_s, "land", M.MAV_CMD_NAV_LAND, (0, 0, 0, nan, nan, nan, nan))

    def _set_mode(self, now_s: float, name: str, main_sub: tuple[int, int]) -> PendingCommand:
        return self._command(now_s, name, M.MAV_CMD_DO_SET_MODE,
                             (px4_modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main_sub[0], main_sub[1], 0, 0, 0, 0))

    def command_hold(self, now_s: float) -> PendingCommand:
        return self._set_mode(now_s, "hold", px4_modes.HOLD)

    def command_offboard(self, now_s: float) -> PendingCommand:
        return self._set_mode(now_s, "offboard", px4_modes.OFFBOARD)

    def command_gripper(self, now_s: float, release: bool = True) -> PendingCommand:
        action = M.GRIPPER_ACTION_RELEASE if release else M.GRIPPER_ACTION_GRAB
        return self._command(now_s, "gripper_release" if release else "gripper_grab", M.MAV_CMD_DO_GRIPPER,
                             (1, action, 0, 0, 0, 0, 0))

    def send_setpoint(self, now_s: float, *, position_m=None, velocity_m_s=None, acceleration_m_s2=None,
                      yaw_rad: Optional[float] = None, yaw_rate_rad_s: Optional[float] = None) -> None:
        ned, mask = _ned_flat_mask(position_m, velocity_m_s, acceleration_m_s2, yaw_rad, yaw_rate_rad_s)
        yaw = frames.yaw_enu_to_ned(float(yaw_rad)) if not mask & IGNORE_YAW else math.nan
        yaw_rate = (float(frames.enu_to_ned([0.0, 0.0, float(yaw_rate_rad_s)])[2])
                    if not mask & IGNORE_YAW_RATE else math.nan)
        self._send_fast(_SETPOINT, self._time_boot_ms(now_s), self.target_sysid, self.target_compid,
                        M.MAV_FRAME_LOCAL_NED, mask, *ned, yaw, yaw_rate)
        self.last_type_mask = mask
        self.stats["setpoints_sent"] += 1

    # ---- lifecycle -------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        """True once a HEARTBEAT from the autopilot has been seen."""
        return self._connected

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.commands.fail_all("link closed")
        try:
            self.transport.close()
        except Exception:                      # a transport that fails to close must not stop the stack
            pass
