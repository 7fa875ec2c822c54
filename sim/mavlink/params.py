"""MAVLink parameter protocol over one vehicle's PX4-named ParamStore.

PX4 reports float parameters as MAV_PARAM_TYPE_REAL32 and integer ones as MAV_PARAM_TYPE_INT32
with *bytewise* encoding: the int32's four bytes travel in the float field's bytes (it advertises
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE). A PARAM_SET the store refuses (out of range,
non-finite, wrong kind) leaves the value unchanged, and the reply PARAM_VALUE carries the old
value, which is how a client learns that the set failed.
"""
from __future__ import annotations

import math
import struct
from typing import Optional, Protocol

from pymavlink.dialects.v20 import common as mavlink

_INT_FORMATS = {mavlink.MAV_PARAM_TYPE_UINT8: "<B", mavlink.MAV_PARAM_TYPE_INT8: "<b",
                mavlink.MAV_PARAM_TYPE_UINT16: "<H", mavlink.MAV_PARAM_TYPE_INT16: "<h",
                mavlink.MAV_PARAM_TYPE_UINT32: "<I", mavlink.MAV_PARAM_TYPE_INT32: "<i"}


def int_to_wire(value: int) -> float:
    """int32 -> the float whose bytes are the int's bytes (PX4 bytewise encoding)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def wire_to_value(param_value: float, param_type: int):
    """Decode a received param_value according to its declared MAV_PARAM_TYPE (None: unsupported)."""
    if param_type == mavlink.MAV_PARAM_TYPE_REAL32:
        return float(param_value)
    fmt = _INT_FORMATS.get(param_type)
    if fmt is None:
        return None
    raw = struct.pack("<f", float(param_value))
    return struct.unpack(fmt, raw[:struct.calcsize(fmt)])[0]


def _as_str(param_id) -> str:
    if isinstance(param_id, (bytes, bytearray)):
        param_id = param_id.decode("ascii", errors="replace")
    return str(param_id).split("\x00", 1)[0]


class ParamInfo(Protocol):
    is_int: bool


class ParamStoreLike(Protocol):
    """One vehicle's parameters (`sim.autopilot.params.ParamStore`)."""
    def names(self) -> list[str]: ...
    def get(self, name: str) -> float: ...
    def set(self, name: str, value: float) -> bool: ...
    def info(self, name: str) -> ParamInfo: ...


class ParamService:
    """Answers PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET for one vehicle."""

    def __init__(self, store: ParamStoreLike):
        self.store = store
        self._names: Optional[list[str]] = None
        self.refused_sets = 0
        self.unknown_requests = 0

    @property
    def names(self) -> list[str]:
        if self._names is None:
            self._names = [str(n) for n in self.store.names()]
        return self._names

    def is_int(self, name: str) -> bool:
        return bool(self.store.info(name).is_int)

    def value_message(self, mav, name: str):
        v = self.store.get(name)
        if self.is_int(name):
            wire, ptype = int_to_wire(int(v)), mavlink.MAV_PARAM_TYPE_INT32
        else:
            wire, ptype = float(v), mavlink.MAV_PARAM_TYPE_REAL32
        names = self.names
        return mav.param_value_encode(name.encode("ascii")[:16], wire, ptype, len(names), names.index(name))

    def request_list(self, mav) -> list:
        return [self.value_message(mav, n) for n in self.names]

    def request_read(self, mav, msg) -> list:
        names = self.names
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                self.unknown_requests += 1
                return []
            return [self.value_message(mav, names[msg.param_index])]
        name = _as_str(msg.param_id)
        if name not in names:
            self.unknown_requests += 1
            return []
        return [self.value_message(mav, name)]

    def set(self, mav, msg) -> tuple[list, str]:
        """(replies, error text or "")."""
        name = _as_str(msg.param_id)
        if name not in self.names:
            self.unknown_requests += 1
            return [], f"unknown parameter {name!r}"
        value = wire_to_value(msg.param_value, msg.param_type)
        err = ""
        if value is None:
            err = f"{name}: unsupported param_type {msg.param_type}"
        elif isinstance(value, float) and not math.isfinite(value):
            err = f"{name}: value must be finite"
        else:
            if self.is_int(name):
                if isinstance(value, float):
                    if value != int(value):
                        err = f"{name}: integer parameter, got {value}"
                    value = int(value)
            else:
                value = float(value)
            if not err and not self.store.set(name, value):
                err = f"{name}: {value} refused (out of range)"
        if err:
            self.refused_sets += 1
        return [self.value_message(mav, name)], err
