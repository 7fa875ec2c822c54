"""MAVLink 2 frames without pymavlink's per-byte Python work (companion side).

pymavlink's generated `common` dialect stays the definition of every message (ids, field order,
struct formats, CRC_EXTRA); this module only avoids its slow parts:

- the frame checksum is `protocol.crc.x25` (compiled), on the frame in place: no slice or
  concatenation per frame. Without the optional `fastcrc` package pymavlink runs a Python loop
  per byte.
- `Packer(cls)`: packs one message type (no strings) into a frame byte-identical to
  `MAVLink.send` (same header, sequence number, trailing-zero truncation, CRC, extension
  defaults), for unsigned links only (signed ones go through pymavlink).
- `scan(data, ...)`: walks a chunk frame by frame (not byte by byte), checks every CRC, and
  returns `Frame`s; a type that is not wanted is only checked, never decoded. Anything unusual
  (junk, MAVLink 1, signed or truncated frames, unknown ids) stops the scan: the rest of the chunk
  goes through pymavlink's own parser, so bad input is handled (and counted) exactly as before.
Shared with the vehicle side (sim/mavlink/telemetry.py). tests/test_mavlink_fuzz.py checks the
frames against pymavlink's encoder and the scanner against pymavlink's parser.
"""
from __future__ import annotations

import inspect
import operator
import struct
from collections import namedtuple
from typing import NamedTuple, Optional

from pymavlink.dialects.v20 import common as M

from protocol.crc import x25, x25crc  # noqa: F401 (x25crc: the codec's public name)

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_MAGIC_V2 = M.PROTOCOL_MARKER_V2
_MAGIC_BYTE = bytes((_MAGIC_V2,))


def fast_decodable(cls) -> bool:
    """Numeric fields only (no strings): one struct.unpack gives every field."""
    return "char" not in cls.fieldtypes


class Packer:
    """Frames of one message type without strings (numeric arrays are fine). `send(mav, fields)`:
    fields in the order of pymavlink's `<name>_encode` arguments; trailing extensions optional."""

    def __init__(self, cls):
        if "char" in cls.fieldtypes:
            raise ValueError(f"{cls.msgname}: strings are left to pymavlink's encoder")
        self.cls, self.msg_id = cls, cls.id
        self.pack = struct.Struct(cls.unpacker.format).pack
        order = [cls.fieldnames.index(n) for n in cls.ordered_fieldnames]
        self.arrays = [(k, cls.array_lengths[k]) for k in order]      # numeric arrays are flattened
        self.flat = not any(cls.array_lengths)
        self.order = None if order == list(range(len(order))) else order
        self.reorder = operator.itemgetter(*order) if self.order is not None and len(order) > 1 else None
        # only the last field an array (ATTITUDE_QUATERNION's repr_offset_q): flattened by one splat
        self.tail_array = (self.order is None and not any(cls.array_lengths[k] for k in order[:-1])
                           and cls.array_lengths[order[-1]] > 0)
        self.crc_extra = int(cls.crc_extra)
        self.id_bytes = struct.pack("<HB", self.msg_id & 0xFFFF, self.msg_id >> 16)
        # defaults of the trailing (extension) fields a caller may leave out, as pymavlink's encoder
        self.defaults = tuple(p.default for p in inspect.signature(cls.__init__).parameters.values())[1:]
        self.n_fields = len(cls.fieldnames)

    def frame(self, mav, fields) -> bytes:
        """What `mav.send(cls(*fields))` writes now on an unsigned link (no side effects)."""
        if len(fields) < self.n_fields:
            fields = tuple(fields) + self.defaults[len(fields):]
        if self.flat:
            payload = self.pack(*(fields if self.reorder is None else self.reorder(fields)))
        elif self.tail_array:
            payload = self.pack(*fields[:-1], *fields[-1])
        else:
            flat = []
            for k, n in self.arrays:
                if n:
                    flat.extend(fields[k])
                else:
                    flat.append(fields[k])
            payload = self.pack(*flat)
        payload = payload.rstrip(b"\x00") or b"\x00"           # MAVLink 2 trailing-zero truncation
        # header fields as _HEADER ("<BBBBBBBHB": magic, len, flags, flags, seq, sys, comp, id16, id8)
        body = bytes((len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent)) + self.id_bytes + payload
        c = x25(body, 0, len(body), self.crc_extra)
        return _MAGIC_BYTE + body + bytes((c & 0xFF, c >> 8))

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



class Frame(NamedTuple):
    msg_id: int
    src_system: int
    src_component: int
    start: int          # payload offset in the scanned chunk
    length: int         # payload length on the wire (MAVLink 2 may truncate trailing zeros)


_DECODERS: dict[int, tuple] = {}


def _decoder(msg_id: int) -> tuple:
    """(record type, unpack, size, array layout or None, unpack_from) of a message type, built once."""
    cls = M.mavlink_map[msg_id]
    rec = namedtuple(cls.msgname.lower(), cls.ordered_fieldnames)
    layout = None
    if any(cls.array_lengths):
        layout = tuple((bool(cls.array_lengths[cls.fieldnames.index(name)]), n)
                       for name, n in zip(cls.ordered_fieldnames, cls.lengths))
    d = _DECODERS[msg_id] = (rec, cls.unpacker.unpack, cls.unpacker.size, layout, cls.unpacker.unpack_from)
    return d


def unpack(data: bytes, f: Frame) -> tuple:
    """The fields of frame `f` as one flat tuple in wire order (pymavlink's `ordered_fieldnames`,
    arrays flattened), truncated trailing zeros restored."""
    d = _DECODERS.get(f.msg_id)
    if d is None:
        d = _decoder(f.msg_id)
    start, length, size = f.start, f.length, d[2]
    if length == size:
        return d[4](data, start)
    return d[1](data[start:start + length] + bytes(size - length))


def decode(data: bytes, f: Frame):
    """The message of frame `f` as a named tuple with pymavlink's field names (arrays as lists)."""
    d = _DECODERS.get(f.msg_id)
    rec, unpack_, size, layout, unpack_from = d if d is not None else _decoder(f.msg_id)
    start, length = f.start, f.length
    flat = unpack_from(data, start) if length == size else unpack_(data[start:start + length] + bytes(size - length))
    if layout is None:
        return rec._make(flat)
    vals, k = [], 0
    for is_array, n in layout:
        if is_array:
            vals.append(list(flat[k:k + n]))
        else:
            vals.append(flat[k])
        k += n
    return rec._make(vals)


_SCAN: dict[int, Optional[tuple]] = {}


def _scan_info(msg_id: int) -> Optional[tuple]:
    """(max payload size, CRC_EXTRA byte) of a known type without strings, else None (cached)."""
    cls = M.mavlink_map.get(msg_id)
    info = None if cls is None or not fast_decodable(cls) else (cls.unpacker.size, int(cls.crc_extra))
    _SCAN[msg_id] = info
    return info


def scan(data: bytes, pos: int = 0) -> tuple[list[Frame], int]:
    """Complete, unsigned MAVLink 2 frames of known types without strings with a good CRC from
    `pos` on, and the offset where that stopped (len(data) when everything was such a frame)."""
    out = []
    n = len(data)
    infos = _SCAN
    while pos + 12 <= n and data[pos] == _MAGIC_V2 and data[pos + 2] == 0:
        plen = data[pos + 1]
        end = pos + 12 + plen
        msg_id = data[pos + 7] | data[pos + 8] << 8 | data[pos + 9] << 16
        info = infos[msg_id] if msg_id in infos else _scan_info(msg_id)
        if end > n or info is None or plen > info[0]:
            break
        if x25(data, pos + 1, end - 2, info[1]) != data[end - 2] | data[end - 1] << 8:
            break
        out.append(Frame(msg_id, data[pos + 5], data[pos + 6], pos + 10, plen))
        pos = end
    return out, pos


def parse(mav, data: bytes, fast_ok: Optional[bool] = None) -> list:
    """Messages in `data`, in order: `Frame`s where `scan` could read them, pymavlink messages
    (incl. MAVLink_bad_data) for everything else. A frame cut by the previous chunk is completed
    by pymavlink; a signed link (`fast_ok` False) uses pymavlink alone."""
    if fast_ok is None:
        fast_ok = mav.signing.secret_key is None
    if not fast_ok:
        return mav.parse_buffer(data) or []
    n = len(data)
    if mav.buf_len() == 0:             # the usual case: whole frames from the first byte
        out, pos = scan(data, 0)
        if pos >= n:
            return out
    else:
        out, pos = [], 0
    while pos < n:
        if mav.buf_len() > 0:          # finish the frame pymavlink holds from the last chunk
            step = pos + max(mav.bytes_needed(), 1)
            out.extend(mav.parse_buffer(data[pos:step]) or [])
            pos = step
            continue
        frames, stop = scan(data, pos)
        out.extend(frames)
        if stop >= n:
            break
        # one frame (or the junk up to the next marker) through pymavlink, then scan again
        nxt = _next_end(data, stop)
        msgs = mav.parse_buffer(data[stop:nxt]) or []
        out.extend(msgs)
        pos = nxt
    return out


def _next_end(data: bytes, pos: int) -> int:
    """End of what pymavlink should see next: the frame at `pos` if its length fits, junk up to
    the next start marker (pymavlink reports it as one bad prefix), else the rest of the chunk
    (a truncated frame stays in pymavlink's buffer for the next chunk)."""
    b = data[pos]
    if b != _MAGIC_V2 and b != M.PROTOCOL_MARKER_V1:
        ends = [k for k in (data.find(bytes((_MAGIC_V2,)), pos), data.find(bytes((M.PROTOCOL_MARKER_V1,)), pos))
                if k >= 0]
        return min(ends) if ends else len(data)
    if b == _MAGIC_V2 and pos + 3 <= len(data):
        flen = 12 + data[pos + 1] + (M.MAVLINK_SIGNATURE_BLOCK_LEN if data[pos + 2] & M.MAVLINK_IFLAG_SIGNED else 0)
        if pos + flen <= len(data):
            return pos + flen
    elif b == M.PROTOCOL_MARKER_V1 and pos + 2 <= len(data):
        flen = 8 + data[pos + 1]
        if pos + flen <= len(data):
            return pos + flen
    return len(data)
