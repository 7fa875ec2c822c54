"""Telemetry frames without pymavlink's per-byte Python work (vehicle side).

pymavlink's `common` dialect still defines every message (id, field order, struct format,
CRC_EXTRA); `Packer` only replaces `MAVLink.send`'s slow parts for unsigned links: one
`struct.pack`, MAVLink 2 trailing-zero truncation, and the CRC-16/MCRF4XX checksum from
`binascii.crc_hqx` (C) on bit-reversed bytes instead of pymavlink's Python loop per byte (used
when the optional `fastcrc` package is missing). The frames are byte-identical to pymavlink's
(tests/test_mavlink_conformance.py compares every packed type); signed links use pymavlink.
"""
from __future__ import annotations

import binascii
import inspect
import struct

from pymavlink.dialects.v20 import common as M

_REV8 = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def x25crc(data: bytes) -> int:
    """MAVLink's checksum: the reflected CRC is the bit-reversed CCITT CRC of bit-reversed bytes."""
    c = binascii.crc_hqx(data.translate(_REV8), 0xFFFF)
    return _REV8[c & 0xFF] << 8 | _REV8[c >> 8]


class Packer:
    """Frames of one message type without strings (numeric arrays are fine). `send(mav, fields)`: fields in the order of
    pymavlink's `<name>_encode` arguments."""

    def __init__(self, cls):
        if "char" in cls.fieldtypes:
            raise ValueError(f"{cls.msgname}: strings are left to pymavlink's encoder")
        self.cls, self.msg_id = cls, cls.id
        self.pack = struct.Struct(cls.unpacker.format).pack
        order = [cls.fieldnames.index(n) for n in cls.ordered_fieldnames]
        self.arrays = [(k, cls.array_lengths[k]) for k in order]      # numeric arrays are flattened
        self.flat = not any(cls.array_lengths)
        self.order = None if order == list(range(len(order))) else order
        self.crc_extra = bytes([cls.crc_extra])
        # defaults of the trailing (extension) fields a caller may leave out, as pymavlink's encoder
        self.defaults = tuple(p.default for p in inspect.signature(cls.__init__).parameters.values())[1:]
        self.n_fields = len(cls.fieldnames)

    def frame(self, mav, fields) -> bytes:
        """What `mav.send(cls(*fields))` writes now on an unsigned link (no side effects)."""
        if len(fields) < self.n_fields:
            fields = tuple(fields) + self.defaults[len(fields):]
        if self.flat:
            payload = self.pack(*(fields if self.order is None else [fields[k] for k in self.order]))
        else:
            flat = []
            for k, n in self.arrays:
                if n:
                    flat.extend(fields[k])
                else:
                    flat.append(fields[k])
            payload = self.pack(*flat)
        payload = payload.rstrip(b"\x00") or b"\x00"
        head = _HEADER.pack(M.PROTOCOL_MARKER_V2, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                            self.msg_id & 0xFFFF, self.msg_id >> 16) + payload
        return head + _CRC.pack(x25crc(head[1:] + self.crc_extra))

    def send(self, mav, fields) -> None:
        """MAVLink.send for these fields (sequence number and counters advance the same way)."""
        if mav.signing.sign_outgoing or mav.send_callback is not None:
            mav.send(self.cls(*fields))
            return
        buf = self.frame(mav, fields)
        mav.file.write(buf)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)


PACKERS = {cls.id: Packer(cls) for cls in (
    M.MAVLink_heartbeat_message, M.MAVLink_sys_status_message, M.MAVLink_system_time_message,
    M.MAVLink_attitude_message, M.MAVLink_attitude_quaternion_message, M.MAVLink_local_position_ned_message,
    M.MAVLink_global_position_int_message, M.MAVLink_gps_raw_int_message, M.MAVLink_extended_sys_state_message,
    M.MAVLink_highres_imu_message, M.MAVLink_vfr_hud_message, M.MAVLink_command_ack_message)}
