"""Telemetry streams of the vehicle endpoint: default rates (PX4's onboard/normal profiles,
raised where the 50 Hz offboard controller needs fresh data), a deterministic sim-time
scheduler, and the encoders that turn the autopilot's state into PX4-style MAVLink messages
(positions and attitudes from the tick's NED/FRD `snapshot.VehicleSnapshot`; mode, thrust and
battery from `bank.estimate(i)`).
"""
from __future__ import annotations

import math

import numpy as np
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from protocol.constants import MAVLINK_SIGNING_EPOCH_UNIX_S, SIM_GNSS_EPOCH_UNIX_S
from sim.autopilot.api import PX4_CUSTOM_MODE, FlightMode
from sim.mavlink.snapshot import BatchedBank, SwarmSnapshots, VehicleSnapshot
from protocol.wire import Frame, decode
from sim.mavlink.telemetry_kernels import KINDS, SLOT_BYTES, clamp_int, encode_frames, heading_cdeg
from sim.mavlink.wire import PACKERS

M = mavlink
# The messages this vehicle streams or sends on request, by name and id.
_STREAMABLE = (
    M.MAVLink_heartbeat_message, M.MAVLink_sys_status_message, M.MAVLink_system_time_message,
    M.MAVLink_attitude_message, M.MAVLink_attitude_quaternion_message, M.MAVLink_local_position_ned_message,
    M.MAVLink_global_position_int_message, M.MAVLink_gps_raw_int_message, M.MAVLink_home_position_message,
    M.MAVLink_extended_sys_state_message, M.MAVLink_battery_status_message, M.MAVLink_highres_imu_message,
    M.MAVLink_vfr_hud_message, M.MAVLink_autopilot_version_message, M.MAVLink_gps_global_origin_message)
ID = {cls.msgname: cls.id for cls in _STREAMABLE}
NAME = {v: k for k, v in ID.items()}
_SYS_STATUS = ID["SYS_STATUS"]
_HEARTBEAT = ID["HEARTBEAT"]

# Hz per message. "onboard": the offboard-API link (14540+i, memory links); "normal": GCS (14550).
DEFAULT_RATES_HZ = {
    "onboard": {"HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "SYSTEM_TIME": 5.0,
                "ATTITUDE": 50.0, "ATTITUDE_QUATERNION": 50.0, "LOCAL_POSITION_NED": 50.0,
                "GLOBAL_POSITION_INT": 50.0, "HIGHRES_IMU": 50.0, "GPS_RAW_INT": 5.0,
                "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5, "VFR_HUD": 10.0},
    "normal": {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "SYSTEM_TIME": 1.0,
               "ATTITUDE": 15.0, "ATTITUDE_QUATERNION": 10.0, "LOCAL_POSITION_NED": 1.0,
               "GLOBAL_POSITION_INT": 5.0, "GPS_RAW_INT": 1.0, "HOME_POSITION": 0.5,
               "BATTERY_STATUS": 0.5, "VFR_HUD": 4.0},
}
MIN_INTERVAL_US = 4000          # 250 Hz: no stream faster than the autopilot loop

# SYS_STATUS sensor bits this vehicle has (PX4 reports the same set for a GNSS multicopter).
SENSORS_PRESENT = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                   | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
                   | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                   | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS
                   | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK)

PX4_FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255     # "v1.15.0", release (255)
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_GRIPPER
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)

_NO_OFFSET_Q = (0.0, 0.0, 0.0, 0.0)   # ATTITUDE_QUATERNION.repr_offset_q: none


def signing_timestamp(t_s: float) -> int:
    """MAVLink 2 signing timestamp (10 us since 2015) of simulated time t_s on the GNSS clock."""
    return int(round((SIM_GNSS_EPOCH_UNIX_S - MAVLINK_SIGNING_EPOCH_UNIX_S + t_s) * 1e5))


class StreamScheduler:
    """Per-link message intervals in integer microseconds of simulated time (deterministic).
    A stream is due when t >= next_due; it then moves on by one interval (no catch-up bursts).
    Streams whose intervals are set together (the link's requests arrive in one poll) stay in
    phase, so the 50 Hz streams of a tick share one snapshot of the estimate."""

    def __init__(self, defaults_hz: dict[str, float]):
        self.default_us = {ID[n]: int(round(1e6 / hz)) for n, hz in defaults_hz.items() if hz > 0}
        self.interval_us: dict[int, int] = dict(self.default_us)
        self.next_due_us: dict[int, int] = {m: 0 for m in self.interval_us}
        self._first_due_us = 0

    def _refresh(self) -> None:
        self._first_due_us = min(self.next_due_us.values(), default=1 << 62)

    def set_interval(self, msg_id: int, interval_us: float, now_us: int) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default, >0 microseconds (clamped to
        MIN_INTERVAL_US). False if this vehicle cannot stream msg_id."""
        if msg_id not in NAME or msg_id == ID["AUTOPILOT_VERSION"] or not math.isfinite(interval_us):
            return False
        if interval_us < 0:
            self.interval_us.pop(msg_id, None)
            self.next_due_us.pop(msg_id, None)
            self._refresh()
            return True
        if interval_us == 0:
            if msg_id not in self.default_us:
                self.interval_us.pop(msg_id, None)
                self.next_due_us.pop(msg_id, None)
                self._refresh()
                return True
            iv = self.default_us[msg_id]
        else:
            iv = max(int(interval_us), MIN_INTERVAL_US)
        self.interval_us[msg_id] = iv
        self.next_due_us[msg_id] = now_us
        self._refresh()
        return True

    def get_interval(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: -1 off, 0 unknown message, else the interval."""
        if msg_id not in NAME:
            return 0
        return self.interval_us.get(msg_id, -1)

    def due(self, now_us: int) -> list[int]:
        """The streams due at `now_us`, heartbeat first, then in the order they were set up."""
        if now_us < self._first_due_us:
            return []
        out = []
        nd, iv = self.next_due_us, self.interval_us
        first = 1 << 62
        for m, nxt in nd.items():          # values change in place: the dict keeps its size
            if now_us >= nxt:
                out.append(m)
                step = iv[m]
                nxt += step
                if nxt <= now_us:
                    nxt = now_us + step
                nd[m] = nxt
            if nxt < first:
                first = nxt
        self._first_due_us = first
        if out and out[0] != _HEARTBEAT and _HEARTBEAT in out:
            out.remove(_HEARTBEAT)
            out.insert(0, _HEARTBEAT)
        return out


# Telemetry that needs nothing of the estimate but the snapshot (no mode, thrust, battery, ...);
# SYSTEM_TIME needs only the clock.
SNAPSHOT_ONLY = frozenset(ID[n] for n in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
                                          "GLOBAL_POSITION_INT", "GPS_RAW_INT", "HIGHRES_IMU", "SYSTEM_TIME"))
# Streams made of the autopilot's estimate: not sent before the estimator has run.
ESTIMATE_STREAMS = frozenset(ID[n] for n in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
                                             "GLOBAL_POSITION_INT", "GPS_RAW_INT", "HIGHRES_IMU", "VFR_HUD",
                                             "GPS_GLOBAL_ORIGIN"))


class TelemetryEncoder:
    """Builds the messages of vehicle `index` of `bank`. Encoders take `(est, t_s)`: `est` is
    `bank.estimate(index)` (None is fine for the SNAPSHOT_ONLY messages, which read only the
    tick's shared snapshot)."""

    def __init__(self, mav: mavlink.MAVLink, sysid: int, home, bank: BatchedBank, index: int,
                 gnss_accuracy_m: float = 0.02):
        self.mav, self.sysid, self.home = mav, sysid, home
        self.bank, self.index = bank, index
        self._swarm = SwarmSnapshots.of(bank)
        self.gnss_accuracy_m = float(gnss_accuracy_m)
        self._snap: VehicleSnapshot | None = None
        self.home_geo = (home.lat_deg, home.lon_deg, home.alt_m)

    def snapshot(self, t_s: float) -> VehicleSnapshot:
        """This vehicle's NED/FRD state at `t_s` (one per tick: every stream of a tick shares it)."""
        snap = self._snap
        if snap is None or snap.t_s != t_s:
            snap = self._snap = VehicleSnapshot(self._swarm.rows_at(t_s), self.index, self.home_geo)
        return snap

    # --- individual messages (field tuples for the hand-packed types, else message objects) ----
    def heartbeat(self, est, t_s):
        mode = FlightMode(int(est.mode))
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if est.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if mode in (FlightMode.MANUAL, FlightMode.POSCTL, FlightMode.ALTCTL):
            base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            if mode == FlightMode.POSCTL:
                base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        else:
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
        if est.failsafe:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE if est.armed else M.MAV_STATE_STANDBY
        return (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                         PX4_CUSTOM_MODE[mode], status, 3)

    def sys_status(self, est, t_s, armable: bool):
        health = SENSORS_PRESENT if armable else SENSORS_PRESENT & ~M.MAV_SYS_STATUS_PREARM_CHECK
        volt_mv, curr_ca, rem = self._battery(est)
        return (SENSORS_PRESENT, SENSORS_PRESENT, health, 250, volt_mv,
                                          curr_ca, rem, 0, 0, 0, 0, 0, 0)

    def gps_raw_int(self, est, t_s):
        s = self.snapshot(t_s)
        lat, lon, alt = s.geo
        vh = math.hypot(s.vel_ned[0], s.vel_ned[1])
        cog = (int(round(math.degrees(math.atan2(s.vel_ned[1], s.vel_ned[0])) * 100)) % 36000
               if vh > 0.1 else 65535)
        acc_mm = self.gnss_accuracy_m * 1e3
        return (
            int(t_s * 1e6), M.GPS_FIX_TYPE_RTK_FIXED, clamp_int(lat * 1e7, -900000000, 900000000),
            clamp_int(lon * 1e7, -1800000000, 1800000000), clamp_int(alt * 1e3, -2**31, 2**31 - 1),
            70, 110, clamp_int(vh * 100, 0, 65534), cog, 22, clamp_int(alt * 1e3, -2**31, 2**31 - 1),
            clamp_int(acc_mm, 0, 2**32 - 1), clamp_int(2 * acc_mm, 0, 2**32 - 1), 50, 0, 0)

    def home_position(self, est, t_s):
        lat, lon, alt = self.home_geo
        return self.mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)),
                                             0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(t_s * 1e6))

    def gps_global_origin(self, est, t_s):
        """The EKF origin, as PX4's stream: the model's local frame is always the mission home
        (lat, lon 1e-7 deg, alt mm; time_usec = when it was set: boot)."""
        lat, lon, alt = self.home_geo
        return self.mav.gps_global_origin_encode(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)), 0)

    def extended_sys_state(self, est, t_s):
        return (M.MAV_VTOL_STATE_MC, int(est.landed_state))

    def _battery(self, est) -> tuple[int, int, int]:
        """Synthetic 4S LiPo: (voltage mV, current cA, remaining %) from the remaining fraction."""
        rem = min(max(float(est.battery_remaining), 0.0), 1.0) if math.isfinite(est.battery_remaining) else 0.0
        volt_mv = int(round(4 * (3.5 + 0.7 * rem) * 1000))
        thrust = float(est.thrust_setpoint) if math.isfinite(est.thrust_setpoint) else 0.0
        curr_a = 40.0 * min(max(thrust, 0.0), 1.0) if est.armed else 0.3
        return volt_mv, int(round(curr_a * 100)), int(round(rem * 100))

    def battery_status(self, est, t_s):
        volt_mv, curr_ca, rem = self._battery(est)
        cell = volt_mv // 4
        voltages = [cell] * 4 + [65535] * 6
        return self.mav.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
                                              voltages, curr_ca, -1, -1, rem)

    def vfr_hud(self, est, t_s):
        s = self.snapshot(t_s)
        vh = math.hypot(s.vel_ned[0], s.vel_ned[1])
        hdg = heading_cdeg(s.euler[2])
        thr = float(est.thrust_setpoint) if math.isfinite(est.thrust_setpoint) else 0.0
        return (vh, vh, 0 if hdg == 65535 else hdg // 100,
                                       clamp_int(thr * 100, 0, 100), s.geo[2], -s.vel_ned[2])

    def autopilot_version(self, est, t_s):
        custom = list(b"5f3a1c2e")                  # 8-byte "git hash" field, fixed
        return self.mav.autopilot_version_encode(CAPABILITIES, PX4_FLIGHT_SW_VERSION, PX4_FLIGHT_SW_VERSION, 0, 0,
                                                 custom, [0] * 8, [0] * 8, 0, 0,
                                                 0x5357_4C49_4654_0000 + self.sysid, [0] * 18)

    def fields(self, msg_id: int, est, t_s: float, armable: bool = True):
        """The fields of message `msg_id` (in pymavlink's `<name>_encode` order) for the Python
        hand-packed types of `wire.PACKERS`; None for the others (the compiled `KINDS` too)."""
        if msg_id == _SYS_STATUS:
            return self.sys_status(est, t_s, armable)
        f = PACKED_FIELDS.get(msg_id)
        return None if f is None else f(self, est, t_s)

    def frame(self, mav, msg_id: int, t_s: float) -> bytes | None:
        """The unsigned frame of a `KINDS` type at `mav`'s next sequence number (None: a field
        does not fit its type)."""
        batch = TelemetryBatch(self._swarm, t_s)
        g = batch.add(self, mav, (KINDS[msg_id],), mav.seq)
        batch.run()
        return batch.frame(g, 0)

    def send(self, mav, msg_id: int, est, t_s: float, armable: bool = True) -> bool:
        """Encode and send `msg_id` on `mav` (hand-packed where possible); False if unknown.
        Raises OverflowError, as struct does, when a compiled type's float does not fit."""
        if msg_id in KINDS:
            data = self.frame(mav, msg_id, t_s)
            if data is None:
                raise OverflowError("float too large to pack with f format")
            send_frame(mav, msg_id, data)
            return True
        f = self.fields(msg_id, est, t_s, armable)
        if f is not None:
            PACKERS[msg_id].send(mav, f)
            return True
        encode = _OBJECT_MESSAGES.get(msg_id)
        if encode is None:
            return False
        mav.send(encode(self, est, t_s))
        return True

    def build(self, msg_id: int, est, t_s: float, armable: bool = True):
        """The message `msg_id` (a pymavlink message object), or None if this vehicle cannot
        produce it."""
        if msg_id in KINDS:
            data = self.frame(self.mav, msg_id, t_s)
            return None if data is None else message_of(msg_id, data)
        f = self.fields(msg_id, est, t_s, armable)
        if f is not None:
            return PACKERS[msg_id].cls(*f)
        encode = _OBJECT_MESSAGES.get(msg_id)
        return None if encode is None else encode(self, est, t_s)


class TelemetryBatch:
    """Frames of the compiled `KINDS` types for any links of one bank's vehicles at one tick, made
    by one call of `telemetry_kernels.encode_frames` over the tick's shared rows. `add` books one
    link's consecutive frames (their kinds, the first one's sequence number) and gives the group's
    index; `run` makes them all; `frames(g)` is the group's frames (None for one whose field
    did not fit), `frame(g, k)` one of them."""
    __slots__ = ("swarm", "t_s", "groups", "kinds", "homes", "_data", "_lengths", "_imu")

    def __init__(self, swarm: SwarmSnapshots, t_s: float):
        self.swarm, self.t_s = swarm, t_s
        self.groups: list[int] = []
        self.kinds: list[int] = []
        self.homes: list[float] = []
        self._data, self._lengths, self._imu = b"", None, False

    def add(self, enc: "TelemetryEncoder", mav, kinds, seq: int) -> int:
        g = len(self.groups) // 6
        self.groups += (enc.index, seq, mav.srcSystem, mav.srcComponent, len(self.kinds), len(kinds))
        self.kinds += kinds
        self.homes += enc.home_geo
        if _IMU_KIND in kinds:
            self._imu = True
        return g

    def run(self) -> None:
        nf = len(self.kinds)
        if not nf:
            return
        rows = self.swarm.rows_at(self.t_s)
        pos_enu, pos_ned, vel_ned = rows.pose_arrays()
        q_ned, rates_frd = rows.att_arrays()
        acc_frd, mag_frd = rows.imu_arrays() if self._imu else (_NO_ROWS, _NO_ROWS)
        out = np.empty(nf * SLOT_BYTES, dtype=np.uint8)
        lengths = np.zeros(nf, dtype=np.int64)
        encode_frames(np.array(self.groups, dtype=np.int64).reshape(-1, 6), np.array(self.kinds, dtype=np.int64),
                      np.array(self.homes, dtype=float).reshape(-1, 3), self.t_s, pos_enu, pos_ned, vel_ned,
                      q_ned, rates_frd, acc_frd, mag_frd, out, lengths)
        self._data, self._lengths = out.tobytes(), lengths.tolist()

    def frames(self, g: int) -> list:
        k0, nk = self.groups[6 * g + 4], self.groups[6 * g + 5]
        data, lengths = self._data, self._lengths
        out = []
        for f in range(k0, k0 + nk):
            n = lengths[f]
            o = f * SLOT_BYTES
            out.append(data[o:o + n] if n else None)
        return out

    def frame(self, g: int, k: int) -> bytes | None:
        f = self.groups[6 * g + 4] + k
        n = self._lengths[f]
        o = f * SLOT_BYTES
        return self._data[o:o + n] if n else None


_IMU_KIND = KINDS[ID["HIGHRES_IMU"]]
_NO_ROWS = np.zeros((0, 3))
KIND_NAMES = {k: NAME[m] for m, k in KINDS.items()}


def message_of(msg_id: int, data: bytes):
    """The pymavlink message object of one unsigned frame `data` of a `KINDS` type (floats as
    the float32 the wire carries: packed again, the same bytes)."""
    rec = decode(data, Frame(msg_id, data[5], data[6], 10, data[1]))
    return mavlink.mavlink_map[msg_id](*rec)


def send_frames(mav, msg_ids, frames: list) -> None:
    """`send_frame` of each frame made (not None) of one group, in order."""
    if mav.signing.sign_outgoing or mav.send_callback is not None:
        for m, data in zip(msg_ids, frames):
            if data is not None:
                mav.send(message_of(m, data))
        return
    write, made, size = mav.file.write, 0, 0
    for data in frames:
        if data is not None:
            write(data)
            made += 1
            size += len(data)
    mav.seq = (mav.seq + made) % 256
    mav.total_packets_sent += made
    mav.total_bytes_sent += size


def send_frame(mav, msg_id: int, data: bytes) -> None:
    """MAVLink.send of one unsigned frame made at `mav.seq` (counters advance the same way); a
    signed link (or one with a send callback) sends its message object through pymavlink."""
    if mav.signing.sign_outgoing or mav.send_callback is not None:
        mav.send(message_of(msg_id, data))
        return
    mav.file.write(data)
    mav.seq = (mav.seq + 1) % 256
    mav.total_packets_sent += 1
    mav.total_bytes_sent += len(data)


_Fields = Callable[[TelemetryEncoder, object, float], tuple]
# msg_id -> the encoder method giving the fields of a hand-packed type (SYS_STATUS aside: it
# also needs the prearm state); the endpoint sends these without the encoder's layers.
PACKED_FIELDS: dict[int, _Fields] = {ID[name]: f for name, f in (
    ("HEARTBEAT", TelemetryEncoder.heartbeat), ("GPS_RAW_INT", TelemetryEncoder.gps_raw_int),
    ("EXTENDED_SYS_STATE", TelemetryEncoder.extended_sys_state), ("VFR_HUD", TelemetryEncoder.vfr_hud))}
# msg_id -> the encoder method giving a pymavlink message object (types with strings or arrays
# the packers leave to pymavlink)
_OBJECT_MESSAGES = {ID["HOME_POSITION"]: TelemetryEncoder.home_position,
                    ID["BATTERY_STATUS"]: TelemetryEncoder.battery_status,
                    ID["AUTOPILOT_VERSION"]: TelemetryEncoder.autopilot_version,
                    ID["GPS_GLOBAL_ORIGIN"]: TelemetryEncoder.gps_global_origin}
