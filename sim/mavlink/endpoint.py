"""VehicleEndpoint: one simulated vehicle as a PX4-compatible MAVLink 2 system.

System id = index + 1, component 1 (MAV_COMP_ID_AUTOPILOT1). Each transport is one link (a PX4
"mavlink instance") with its own parser, sequence numbers and stream rates: the first link uses
the onboard rate profile, further ones the normal (GCS) profile unless told otherwise. Replies
(acks, params, requested messages) go back on the link the request came from; STATUSTEXT goes
on every link. Everything runs on simulated time `t_s` passed to `update`, so lockstep runs
are deterministic. Bad input never raises out of `update`: it is counted in `stats`.

Security (docs/MAVLINK.md, "Security"): with a signing key every link signs and verifies through
one `protocol.signing.SigningStreams` (replay state per signing stream, shared by the links);
SETUP_SIGNING is obeyed only on `trusted_links`; `command_sources` lists the (system, component)
ids whose commands and setpoints are obeyed (None: anyone, as PX4).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterable, Optional, Protocol, Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from protocol import wire
from protocol.mav_enums import MavResult
from protocol.signing import SigningStreams, VerifiedMAVLink, is_disable_key
from protocol.transport import ByteTransport
from sim.autopilot.api import OffboardSetpoint, VehicleEstimate
from sim.autopilot.failure_injection import FailureInjector
from sim.mavlink.commands import Ack, CommandBank, CommandService
from sim.mavlink import guided_commands
from sim.mavlink.gripper import GripperAck, PayloadGripper
from sim.mavlink.mission_protocol import MissionProtocol
from sim.mavlink.offboard import decode_attitude_target, decode_global_int, decode_local_ned, decode_local_ned_fields
from sim.mavlink.params import ParamService, ParamStoreLike
from sim.mavlink.snapshot import EstimateArrays
from sim.mavlink.telemetry import (DEFAULT_RATES_HZ, ESTIMATE_STREAMS, ID, NAME, PACKED_FIELDS, SNAPSHOT_ONLY,
                                   StreamScheduler, TelemetryBatch, TelemetryEncoder, send_frames,
                                   signing_timestamp)
from sim.mavlink.telemetry_kernels import KINDS
from sim.mavlink.transport import DatagramTransport
from sim.mavlink.wire import PACKERS

M = mavlink
COMPONENT_ID = M.MAV_COMP_ID_AUTOPILOT1
MAX_RX_BYTES_PER_UPDATE = 16384   # per link: a flood cannot stall the simulation
_DATAGRAM_BYTES = 1400            # outgoing frames are packed into datagrams up to this size
_SYS_STATUS = ID["SYS_STATUS"]
_GPS_RAW_INT = ID["GPS_RAW_INT"]
_GPS_GLOBAL_ORIGIN = ID["GPS_GLOBAL_ORIGIN"]
_OVERFLOW = "float too large to pack with f format"     # struct's words for a float32 that overflows
_SETPOINT_ID = M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED
_UNSIGNED_OK = frozenset((M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_RADIO_STATUS))
_UNSIGNED_OK_TRUSTED = _UNSIGNED_OK | {M.MAVLINK_MSG_ID_SETUP_SIGNING}   # a trusted link may set the key unsigned
# commands any source may send under a restrictive command-source policy: they only read
_READ_ONLY_COMMANDS = frozenset((M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_GET_MESSAGE_INTERVAL,
                                 M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES))
MISSION_MESSAGES = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                    "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                    "MISSION_SET_CURRENT")
_MISSION_READS = frozenset(("MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"))
FOREIGN_NOTICE_PERIOD_S = 10.0    # a refused source is reported again after this much sim time
FOREIGN_NOTICE_GAP_S = 1.0        # and at most one such STATUSTEXT per this (spoofed ids cannot flood)
# SET_POSITION_TARGET_LOCAL_NED field -> index in its wire order (wire.unpack), and the x..afz slice
_SP = {name: k for k, name in enumerate(M.MAVLink_set_position_target_local_ned_message.ordered_fieldnames)}
_SP_LIN = slice(_SP["x"], _SP["afz"] + 1)
_SP_TS, _SP_TC, _SP_FRAME, _SP_MASK, _SP_YAW, _SP_YAW_RATE = (_SP[k] for k in (
    "target_system", "target_component", "coordinate_frame", "type_mask", "yaw", "yaw_rate"))


class EndpointBank(CommandBank, Protocol):
    """What a VehicleEndpoint needs of its autopilot (`sim.autopilot.bank.AutopilotBank`; the
    tests' fakes implement the same)."""
    est: EstimateArrays                 # batched estimate arrays: the telemetry snapshots
    estimate_valid: bool                # False until the estimator has run: no attitude/position sent
    failsafe: np.ndarray                # (N,) bool
    params: Sequence[ParamStoreLike]    # vehicle i's PX4-named parameters

    def estimate(self, i: int) -> VehicleEstimate: ...
    def armable(self, i: int) -> bool: ...
    def pop_status_text(self, i: int) -> list[tuple[int, str]]: ...
    def set_offboard_setpoint(self, i: int, sp: OffboardSetpoint, t_s: float) -> Optional[int]: ...


@dataclass
class EndpointStats:
    rx_bytes: int = 0
    rx_messages: int = 0
    rx_bad_frames: int = 0          # CRC/length/prefix errors (pymavlink BAD_DATA)
    rx_bad_signature: int = 0       # unsigned, badly signed or replayed while a key is configured
    setup_signing_refused: int = 0  # SETUP_SIGNING on a link that is not trusted
    foreign_refused: int = 0        # commands/setpoints from a source not in command_sources
    origin_sets_ignored: int = 0    # SET_GPS_GLOBAL_ORIGIN other than the home: the model's frame cannot move
    ignored_other_target: int = 0   # addressed to another system/component
    ignored_unhandled: int = 0      # valid messages this vehicle does not act on
    commands: int = 0
    commands_unsupported: int = 0
    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    handler_errors: int = 0         # exceptions caught while acting on a message (a bug or a bank refusal)
    tx_messages: int = 0
    tx_bytes: int = 0
    last_error: str = ""
    rejected_reasons: dict = field(default_factory=dict)


class _Buffered:
    """File object for pymavlink and the packers: collects frames (`write` is the list's
    append), flushes them as datagrams of up to _DATAGRAM_BYTES, frames never split."""

    def __init__(self, transport, stats: EndpointStats):
        self.transport, self.stats = transport, stats
        self.parts: list[bytes] = []
        self.write = self.parts.append

    def flush(self) -> None:
        parts = self.parts
        if not parts:
            return
        total = sum(map(len, parts))
        self.stats.tx_messages += len(parts)
        self.stats.tx_bytes += total
        if total <= _DATAGRAM_BYTES:
            data = b"".join(parts)
            parts.clear()
            self.transport.write(data)
            return
        chunks, chunk, size = [], [], 0
        for buf in parts:                # greedy: a frame that does not fit starts the next one
            if chunk and size + len(buf) > _DATAGRAM_BYTES:
                chunks.append(b"".join(chunk))
                chunk, size = [], 0
            chunk.append(buf)
            size += len(buf)
        chunks.append(b"".join(chunk))
        parts.clear()
        for data in chunks:
            self.transport.write(data)


class _Link:
    """One MAVLink link of the endpoint: its transport, parser/sequence numbers, stream rates."""

    def __init__(self, transport: ByteTransport, profile: str, sysid: int, link_id: int, stats: EndpointStats,
                 rates_hz: Optional[dict], signing: Optional[SigningStreams], trusted: bool):
        self.transport, self.profile = transport, profile
        self.link_id, self.trusted = link_id, trusted
        # UDP keeps datagram boundaries: a frame cut short by its datagram is dropped at once
        self.datagrams = isinstance(transport, DatagramTransport)
        self.out = _Buffered(transport, stats)
        self.mav = VerifiedMAVLink(self.out, srcSystem=sysid, srcComponent=COMPONENT_ID)
        self.mav.robust_parsing = True
        rates = dict(DEFAULT_RATES_HZ[profile])
        for k, hz in (rates_hz or {}).items():
            rates[NAME.get(k, k) if isinstance(k, int) else str(k)] = float(hz)
        unknown = set(rates) - set(ID)
        if unknown:
            raise ValueError(f"rates_hz: this vehicle cannot stream {sorted(unknown)}; it can stream {sorted(ID)}")
        self.streams = StreamScheduler(rates)
        self.sign(signing)

    def sign(self, signing: Optional[SigningStreams]) -> None:
        """Sign and verify with the vehicle's shared signing state (None: unsigned)."""
        allowed = _UNSIGNED_OK_TRUSTED if self.trusted else _UNSIGNED_OK
        self.mav.use_signing(signing, self.link_id, allowed.__contains__)


def update_endpoints(endpoints: Sequence["VehicleEndpoint"], t_s: float) -> None:
    """`VehicleEndpoint.update(t_s)` of every endpoint, their snapshot telemetry (`telemetry_kernels.
    KINDS`) made in one compiled call per bank: each endpoint's receive half and its due streams
    before the first compiled type, then the batch, then each one's booked streams in order, its
    mission protocol and flush. Each link's bytes are those of the endpoints updated one by one
    (an endpoint's receive half changes only its own vehicle's state)."""
    batches: dict[int, TelemetryBatch] = {}
    plans = []
    for ep in endpoints:
        ep._update_receive(t_s)
        swarm = ep.encoder._swarm
        batch = batches.get(id(swarm))
        if batch is None:
            batch = batches[id(swarm)] = TelemetryBatch(swarm, float(t_s))
        plans.append(ep._plan_due(batch))
    for batch in batches.values():
        batch.run()
    for ep, plan in zip(endpoints, plans):
        if plan:
            ep._send_booked(plan, batches[id(ep.encoder._swarm)])
        ep._update_finish()


class VehicleEndpoint:
    """See the module docstring. `transport` is one transport or a sequence of them (links)."""

    def __init__(self, index: int, bank: EndpointBank, transport, home, gripper: Optional[Callable[[int, bool], None]] = None,
                 rates_hz: Optional[dict] = None, signing_key: Optional[bytes] = None, *,
                 profiles: Optional[Sequence[str]] = None, gnss_accuracy_m: float = 0.02,
                 max_rx_bytes_per_update: int = MAX_RX_BYTES_PER_UPDATE, sysid: Optional[int] = None,
                 command_sources: Optional[Iterable[tuple[int, int]]] = None, trusted_links: Sequence[int] = (),
                 failures: Optional[FailureInjector] = None):
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"signing_key must be 32 bytes (MAVLink 2 secret key), got {len(signing_key)}")
        # sysid: default index + 1; lockstep swarms of > 255 robots pass a wrapped id (each
        # memory pipe is point to point, so ids only need to be unique per link)
        self.index, self.sysid = int(index), int(index) + 1 if sysid is None else int(sysid)
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"vehicle index {index}: MAVLink system ids are 1..255")
        self.bank, self.home, self.gripper = bank, home, gripper
        self.stats = EndpointStats()
        transports = list(transport) if isinstance(transport, (list, tuple)) else [transport]
        profiles = list(profiles) if profiles else ["onboard"] + ["normal"] * (len(transports) - 1)
        trusted = {int(k) for k in trusted_links}
        if not trusted <= set(range(len(transports))):
            raise ValueError(f"trusted_links {sorted(trusted)}: this vehicle has links 0..{len(transports) - 1}")
        self.signing = None if signing_key is None else SigningStreams(signing_key, signing_timestamp(0.0))
        self.links = [_Link(tr, pr, self.sysid, k, self.stats, rates_hz, self.signing, k in trusted)
                      for k, (tr, pr) in enumerate(zip(transports, profiles))]
        self.command_sources = None if command_sources is None else _check_sources(command_sources)
        self.foreign_sources: dict[tuple[int, int], int] = {}    # refused (system, component) -> count
        self._foreign_noticed: dict[tuple[int, int], float] = {}
        self._last_foreign_notice_s = -math.inf
        self.max_rx_bytes = int(max_rx_bytes_per_update)
        self.encoder = TelemetryEncoder(self.links[0].mav, self.sysid, home, bank, self.index, gnss_accuracy_m)
        self.commands = CommandService(self.index, bank, home.alt_m)
        guided_commands.register(self.commands, bank, home)
        self.params = ParamService(bank.params[self.index])
        self.grip = PayloadGripper(None if gripper is None else (lambda release: gripper(self.index, release)),
                                   bank.params[self.index].get("PD_GRIPPER_TO"))
        self.failures = failures
        self.missions = MissionProtocol(bank.nav(self.index), home.lat_deg, home.lon_deg, home.alt_m, self.statustext)
        self._t_s = 0.0
        self._est = None
        self._failsafe = False

    @property
    def signed(self) -> bool:
        return self.signing is not None

    # --- main loop ---------------------------------------------------------------------------
    def update(self, t_s: float) -> None:
        """Read incoming bytes (bounded), act on them, send due telemetry. Never raises on input."""
        update_endpoints((self,), t_s)

    def _update_receive(self, t_s: float) -> None:
        """The first half of `update`: the incoming bytes acted on, the autopilot's notices sent."""
        self._t_s, self._est = float(t_s), None
        if self.signing is not None:
            self.signing.advance(signing_timestamp(self._t_s))
            for link in self.links:
                link.mav.sync_clock()
        for link in self.links:
            self._receive(link)
        if self.grip.job is not None:
            self._send_gripper_acks(self.grip.update(self._t_s))
        self._forward_status_text()
        self._check_failsafe()

    def _plan_due(self, batch: TelemetryBatch) -> list:
        """Each link's due telemetry up to its first compiled type sent now; the rest booked in
        order, per link (link, items): a Python-encoded type's msg_id, or a run of compiled types
        [first seq, kinds, msg_ids, group in `batch`] at the sequence numbers they get if every
        message before them sends one frame."""
        now_us = int(round(self._t_s * 1e6))
        valid = self.bank.estimate_valid
        plans = []
        for link in self.links:
            due = link.streams.due(now_us)
            if not due:
                continue
            rest = run = None
            seq = 0
            for msg_id in due:
                if not valid and msg_id in ESTIMATE_STREAMS:
                    continue                   # as PX4 before its EKF initialises: nothing to report
                kind = KINDS.get(msg_id)
                if kind is None:
                    if rest is None:
                        self._send_now(link, msg_id)
                    else:
                        rest.append(msg_id)
                        run = None
                        seq += 1
                    continue
                if rest is None:
                    rest, seq = [], link.mav.seq
                if run is None:
                    run = [seq % 256, [], []]
                    rest.append(run)
                run[1].append(kind)
                run[2].append(msg_id)
                seq += 1
            if rest:
                enc, mav = self.encoder, link.mav
                for item in rest:
                    if type(item) is list:
                        item.append(batch.add(enc, mav, item[1], item[0]))
                plans.append((link, rest))
        return plans

    def _send_booked(self, plans: list, batch: TelemetryBatch) -> None:
        """The booked telemetry in order: a run booked at another sequence number than the link's
        now (a message before it sent none) is made again for this one."""
        for link, rest in plans:
            mav = link.mav
            for item in rest:
                if type(item) is int:
                    self._send_now(link, item)
                    continue
                seq0, kinds, msg_ids, g = item
                if seq0 == mav.seq:
                    frames = batch.frames(g)
                else:
                    again = TelemetryBatch(self.encoder._swarm, self._t_s)
                    g = again.add(self.encoder, mav, kinds, mav.seq)
                    again.run()
                    frames = again.frames(g)
                if None in frames:             # a NaN/odd estimate must not kill the vehicle's link
                    for m, data in zip(msg_ids, frames):
                        if data is None:
                            self._error(f"telemetry {NAME[m]}: {_OVERFLOW}")
                send_frames(mav, msg_ids, frames)

    def _update_finish(self) -> None:
        """The last part of `update`: the mission protocol's timers, every link's frames flushed."""
        self.missions.poll(self._t_s, self.links)
        for link in self.links:
            link.out.flush()

    def close(self) -> None:
        for link in self.links:
            link.transport.close()

    # --- helpers -----------------------------------------------------------------------------
    def estimate(self):
        if self._est is None:
            self._est = self.bank.estimate(self.index)
            self._note_failsafe(bool(self._est.failsafe))
        return self._est

    def _note_failsafe(self, active: bool) -> None:
        if active and not self._failsafe:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Failsafe activated")
        self._failsafe = active

    def _check_failsafe(self) -> None:
        """Failsafe onset -> STATUSTEXT, every update."""
        try:
            self._note_failsafe(bool(self.bank.failsafe[self.index]))
        except Exception as err:
            self._error(f"failsafe state: {err}")

    def armable(self) -> bool:
        """The prearm checks pass (SYS_STATUS PREARM_CHECK health bit)."""
        return bool(self.bank.armable(self.index))

    def _forward_status_text(self) -> None:
        """The autopilot's own STATUSTEXT queue (PX4 reports denials and failsafes this way)."""
        try:
            for severity, text in self.bank.pop_status_text(self.index):
                self.statustext(int(severity), str(text))
        except Exception as err:
            self._error(f"status text: {err}")

    def _send_now(self, link: _Link, msg_id: int) -> None:
        """One due stream of a Python-encoded type, the hand-packed ones without the encoder's layers."""
        fields = PACKED_FIELDS.get(msg_id)
        if fields is None:                     # SYS_STATUS (armable), pymavlink-encoded types
            self._send_telemetry(link, msg_id)
            return
        try:
            vals = fields(self.encoder, None if msg_id in SNAPSHOT_ONLY else self.estimate(), self._t_s)
            if msg_id == _GPS_RAW_INT and self.failures is not None and self.failures.gnss_fault(self.index):
                vals = self.failures.gps_raw_int(self.index, vals)
                if vals is None:
                    return
            PACKERS[msg_id].send(link.mav, vals)
        except Exception as err:               # a NaN/odd estimate must not kill the vehicle's link
            self._error(f"telemetry {NAME.get(msg_id, msg_id)}: {err}")

    def _send_telemetry(self, link: _Link, msg_id: int) -> bool:
        try:
            # the tick's snapshot carries all that the position/attitude streams need
            est = None if msg_id in SNAPSHOT_ONLY else self.estimate()
            return self.encoder.send(link.mav, msg_id, est, self._t_s,
                                     self.armable() if msg_id == _SYS_STATUS else True)
        except Exception as err:       # a NaN/odd estimate must not kill the vehicle's link
            self._error(f"telemetry {NAME.get(msg_id, msg_id)}: {err}")
            return False

    def statustext(self, severity: int, text: str) -> None:
        for link in self.links:
            link.mav.send(link.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def _error(self, text: str) -> None:
        self.stats.handler_errors += 1
        self.stats.last_error = text

    def _reject(self, reason: str) -> None:
        self.stats.setpoints_rejected += 1
        key = reason.split(" [")[0].split(" -")[0]
        self.stats.rejected_reasons[key] = self.stats.rejected_reasons.get(key, 0) + 1

    def _commander_ok(self, src_system: int, src_component: int) -> bool:
        """The command-source policy: True if (src_system, src_component) may command this
        vehicle; a refusal is counted and reported by STATUSTEXT (rate-limited)."""
        allowed = self.command_sources
        src = (src_system, src_component)
        if allowed is None or src in allowed:
            return True
        self.stats.foreign_refused += 1
        self.foreign_sources[src] = self.foreign_sources.get(src, 0) + 1
        last, t = self._foreign_noticed.get(src), self._t_s
        if (last is None or t - last >= FOREIGN_NOTICE_PERIOD_S) and t - self._last_foreign_notice_s >= FOREIGN_NOTICE_GAP_S:
            self._foreign_noticed[src] = self._last_foreign_notice_s = t
            self.statustext(M.MAV_SEVERITY_WARNING, f"Refused commands from {src_system}/{src_component}: not listed")
        return False

    def _for_me(self, msg) -> bool:
        """Addressed to this vehicle (or broadcast); every handled type but SET_MODE and
        TIMESYNC has target_system and target_component."""
        ts, tc = msg.target_system, msg.target_component
        if ts not in (0, self.sysid) or tc not in (0, COMPONENT_ID):
            self.stats.ignored_other_target += 1
            return False
        return True

    # --- receive -----------------------------------------------------------------------------
    def _receive(self, link: _Link) -> None:
        tr = link.transport
        try:
            chunks = tr.read_datagrams(self.max_rx_bytes) if link.datagrams else [tr.read(self.max_rx_bytes)]
        except Exception as err:
            self._error(f"transport read: {err}")
            return
        for data in chunks:
            if data:
                self._parse(link, data, datagram=link.datagrams)

    def _parse(self, link: _Link, data: bytes, datagram: bool) -> None:
        self.stats.rx_bytes += len(data)
        mav = link.mav
        try:
            msgs = wire.parse(mav, data, fast_ok=not self.signed)
        except Exception as err:       # pymavlink raising despite robust_parsing: drop the buffer
            msgs = []
            mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, M.HEADER_LEN_V1 + 2
            self.stats.rx_bad_frames += 1
            self._error(f"parser: {err}")
        if datagram and mav.buf_len() > 0:  # a frame cut short by its datagram: never completes
            mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, M.HEADER_LEN_V1 + 2
            self.stats.rx_bad_frames += 1
        for msg in msgs:
            if type(msg) is wire.Frame:    # CRC-checked by the scanner: setpoints decoded directly
                if msg.msg_id == _SETPOINT_ID and not (msg.src_system == self.sysid and msg.src_component == COMPONENT_ID):
                    self.stats.rx_messages += 1
                    try:
                        self._on_setpoint_fields(wire.unpack(data, msg), msg.src_system, msg.src_component)
                    except Exception as err:
                        self._error(f"SET_POSITION_TARGET_LOCAL_NED: {type(err).__name__}: {err}")
                    continue
                msg = mav.decode(bytearray(data[msg.start - 10:msg.start + msg.length + 2]))
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                if "signature" in str(msg.reason):
                    self.stats.rx_bad_signature += 1
                else:
                    self.stats.rx_bad_frames += 1
                continue
            self.stats.rx_messages += 1
            if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == COMPONENT_ID:
                continue               # our own frames echoed back
            handler = self._HANDLERS.get(mtype)
            if handler is None:
                self.stats.ignored_unhandled += 1
                continue
            try:
                handler(self, link, msg)
            except Exception as err:
                self._error(f"{mtype}: {type(err).__name__}: {err}")

    def _ack(self, link: _Link, msg, command: int, ack: Ack) -> None:
        link.mav.send(link.mav.command_ack_encode(command, int(ack.result), int(ack.progress), int(ack.result_param2),
                                                  msg.get_srcSystem(), msg.get_srcComponent()))

    def _command(self, link: _Link, msg, command: int, params: list[float], frame=None) -> None:
        self.stats.commands += 1
        if command not in _READ_ONLY_COMMANDS and not self._commander_ok(msg.get_srcSystem(), msg.get_srcComponent()):
            self._ack(link, msg, command, Ack(MavResult.DENIED))
            return
        ops = _Ops(self, link, msg)
        for ack in self.commands.handle(command, params, ops, frame):
            if ack.result == MavResult.UNSUPPORTED:
                self.stats.commands_unsupported += 1
            self._ack(link, msg, command, ack)

    def _on_command_long(self, link, msg):
        if self._for_me(msg):
            p = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4),
                 float(msg.param5), float(msg.param6), float(msg.param7)]
            self._command(link, msg, int(msg.command), p)

    def _on_command_int(self, link, msg):
        if self._for_me(msg):
            p = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4),
                 float(msg.x), float(msg.y), float(msg.z)]
            self._command(link, msg, int(msg.command), p, frame=int(msg.frame))

    def _on_set_mode(self, link, msg):
        if msg.target_system not in (0, self.sysid):
            self.stats.ignored_other_target += 1
            return
        main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
        self.stats.commands += 1
        if not self._commander_ok(msg.get_srcSystem(), msg.get_srcComponent()):
            self._ack(link, msg, M.MAV_CMD_DO_SET_MODE, Ack(MavResult.DENIED))
            return
        self._ack(link, msg, M.MAV_CMD_DO_SET_MODE, Ack(self.commands.set_mode(msg.base_mode, main, sub)))

    def _on_setpoint(self, link, msg):
        if not self._for_me(msg) or not self._commander_ok(msg.get_srcSystem(), msg.get_srcComponent()):
            return
        heading = math.nan
        if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
            heading = self.encoder.snapshot(self._t_s).euler[2]
        self._apply_setpoint(*decode_local_ned(msg, heading))

    def _on_setpoint_fields(self, v: tuple, src_system: int, src_component: int) -> None:
        """`_on_setpoint` of a frame's unpacked fields (wire order, `_SP`), no message object."""
        ts, tc = v[_SP_TS], v[_SP_TC]
        if ts not in (0, self.sysid) or tc not in (0, COMPONENT_ID):
            self.stats.ignored_other_target += 1
            return
        if self.command_sources is not None and not self._commander_ok(src_system, src_component):
            return
        frame, heading = v[_SP_FRAME], math.nan
        if frame != M.MAV_FRAME_LOCAL_NED:
            heading = self.encoder.snapshot(self._t_s).euler[2]
        sp, reason = decode_local_ned_fields(frame, v[_SP_MASK], v[_SP_LIN], v[_SP_YAW], v[_SP_YAW_RATE], heading)
        self._apply_setpoint(sp, reason)

    def _on_attitude_target(self, link, msg):
        if not self._for_me(msg) or not self._commander_ok(msg.get_srcSystem(), msg.get_srcComponent()):
            return
        sp, reason = decode_attitude_target(msg.type_mask, msg.q, msg.thrust,
                                            (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate))
        if sp is None:
            self._reject(reason)
            return
        if int(self.bank.set_offboard_attitude(self.index, sp, self._t_s)) != MavResult.ACCEPTED:
            self._reject("autopilot refused")
            return
        self.stats.setpoints_accepted += 1

    def _on_setpoint_global(self, link, msg):
        if not self._for_me(msg) or not self._commander_ok(msg.get_srcSystem(), msg.get_srcComponent()):
            return
        self._apply_setpoint(*decode_global_int(msg, self.home))

    def _on_manual_control(self, link, msg):
        if msg.target not in (0, self.sysid):
            self.stats.ignored_other_target += 1
            return
        if not self._commander_ok(msg.get_srcSystem(), msg.get_srcComponent()):
            return
        if int(self.bank.set_manual_control(self.index, msg.x, msg.y, msg.z, msg.r, self._t_s)) != MavResult.ACCEPTED:
            self._reject("manual control refused")

    def _apply_setpoint(self, sp, reason: str) -> None:
        if sp is None:
            self._reject(reason)
            return
        result = self.bank.set_offboard_setpoint(self.index, sp, self._t_s)
        if result is not None and int(result) != MavResult.ACCEPTED:
            self._reject("autopilot refused")
            return
        self.stats.setpoints_accepted += 1

    def _on_timesync(self, link, msg):
        if msg.tc1 == 0:              # a request: answer with our clock, echo theirs
            link.mav.send(link.mav.timesync_encode(int(round(self._t_s * 1e9)), msg.ts1))

    def _on_param_request_list(self, link, msg):
        if self._for_me(msg):
            for m in self.params.request_list(link.mav):
                link.mav.send(m)

    def _on_param_request_read(self, link, msg):
        if self._for_me(msg):
            for m in self.params.request_read(link.mav, msg):
                link.mav.send(m)

    def _on_param_set(self, link, msg):
        if not self._for_me(msg) or not self._commander_ok(msg.get_srcSystem(), msg.get_srcComponent()):
            return
        replies, err = self.params.set(link.mav, msg)
        for m in replies:
            link.mav.send(m)
        if err:
            self.statustext(M.MAV_SEVERITY_WARNING, f"param set: {err}")

    def _on_mission(self, link, msg):
        """The mission protocol (sim/mavlink/mission_protocol.py); uploads, clears and
        set-current fall under the command-source policy, reads do not."""
        if self._for_me(msg) and (msg.get_type() in _MISSION_READS
                                  or self._commander_ok(msg.get_srcSystem(), msg.get_srcComponent())):
            self.missions.handle(link, msg, self._t_s)

    def _on_setup_signing(self, link, msg):
        """A new signing key (all zeros and timestamp 0: signing off), obeyed on a trusted link
        only (PX4 takes it only over USB); refused elsewhere, signed or not."""
        if not self._for_me(msg):
            return
        if not link.trusted:
            self.stats.setup_signing_refused += 1
            self.statustext(M.MAV_SEVERITY_WARNING, "SETUP_SIGNING refused: not a trusted link")
            return
        key, start = bytes(msg.secret_key), int(msg.initial_timestamp)
        if is_disable_key(key, start):
            self.signing = None
        elif self.signing is None:
            self.signing = SigningStreams(key, max(start, signing_timestamp(self._t_s)))
        else:
            self.signing.rekey(key, start)
        for each in self.links:
            each.sign(self.signing)
        self.statustext(M.MAV_SEVERITY_NOTICE, "Signing key set" if self.signing is not None else "Signing off")

    def _on_set_gps_global_origin(self, link, msg):
        """As PX4's receiver (v1.12 mavlink_receiver.cpp): obeyed only when addressed to this
        system id (0 is not taken), answered with GPS_GLOBAL_ORIGIN at once whoever it was for.
        The model's local frame is the mission home and cannot move: the answer is always the
        home, another origin is counted, not applied."""
        home = self.encoder.gps_global_origin(None, self._t_s)
        if msg.target_system != self.sysid:
            self.stats.ignored_other_target += 1
        elif (msg.latitude, msg.longitude, msg.altitude) != (home.latitude, home.longitude, home.altitude):
            self.stats.origin_sets_ignored += 1
        if self.bank.estimate_valid:                    # PX4: no GPS_GLOBAL_ORIGIN before EKF2 has one
            link.mav.send(home)

    def _on_heartbeat(self, link, msg):
        pass                            # peers' heartbeats: nothing to do (no GCS-loss failsafe here)

    _HANDLERS = {
        "COMMAND_LONG": _on_command_long, "COMMAND_INT": _on_command_int, "SET_MODE": _on_set_mode,
        "SET_POSITION_TARGET_LOCAL_NED": _on_setpoint, "TIMESYNC": _on_timesync,
        "SET_ATTITUDE_TARGET": _on_attitude_target, "MANUAL_CONTROL": _on_manual_control, "SET_POSITION_TARGET_GLOBAL_INT": _on_setpoint_global,
        "PARAM_REQUEST_LIST": _on_param_request_list, "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        **dict.fromkeys(MISSION_MESSAGES, _on_mission),
        "HEARTBEAT": _on_heartbeat, "SETUP_SIGNING": _on_setup_signing,
        "SET_GPS_GLOBAL_ORIGIN": _on_set_gps_global_origin,
    }

    # --- gripper -----------------------------------------------------------------------------
    def _send_gripper_acks(self, acks: list[GripperAck]) -> None:
        if self.grip.last_error:
            self._error(self.grip.last_error)
            self.grip.last_error = ""
        for result, progress, (link, sysid, compid) in acks:
            link.mav.send(link.mav.command_ack_encode(M.MAV_CMD_DO_GRIPPER, int(result), progress, 0, sysid, compid))


def _check_sources(sources: Iterable[tuple[int, int]]) -> frozenset:
    out = set()
    for src in sources:
        sysid, compid = (int(x) for x in src)
        if not (1 <= sysid <= 255 and 0 <= compid <= 255):
            raise ValueError(f"command_sources: ({sysid}, {compid}) is not a MAVLink source "
                             f"(system 1..255, component 0..255)")
        out.add((sysid, compid))
    return frozenset(out)


class _Ops:
    """CommandOps for one request (knows the link and the requester)."""

    def __init__(self, ep: VehicleEndpoint, link: _Link, msg):
        self.ep, self.link, self.msg = ep, link, msg

    def send_message_now(self, msg_id: int) -> bool:
        if msg_id == _GPS_GLOBAL_ORIGIN and not self.ep.bank.estimate_valid:
            return False                                 # PX4: DENIED while EKF2 has no origin
        return msg_id in NAME and self.ep._send_telemetry(self.link, msg_id)

    def set_message_interval(self, msg_id: int, interval_us: float) -> bool:
        return self.link.streams.set_interval(msg_id, interval_us, int(round(self.ep._t_s * 1e6)))

    def send_message_interval(self, msg_id: int) -> None:
        mav = self.link.mav
        mav.send(mav.message_interval_encode(msg_id, self.link.streams.get_interval(msg_id)))

    def gripper(self, action: float) -> list[Ack]:
        """DO_GRIPPER (sim/mavlink/gripper.py): its acks are sent here, some to an earlier requester."""
        msg = self.msg
        self.ep._send_gripper_acks(self.ep.grip.command(self.ep._t_s, action, (self.link, msg.get_srcSystem(),
                                                                              msg.get_srcComponent())))
        return []

    def inject_failure(self, unit: float, failure_type: float, instance: float) -> Ack:
        ep = self.ep
        if ep.failures is None:
            return Ack(MavResult.UNSUPPORTED)
        return Ack(ep.failures.inject(ep.index, unit, failure_type, instance))
