"""MAVLink's frame checksum, X.25 (CRC-16/MCRF4XX), in one compiled implementation: called per
frame by the codec (protocol/wire.py: packing and scanning) and compiled into the vehicle's
batched telemetry (sim/mavlink/telemetry_kernels.py), so both check the same code against
pymavlink (tests/test_mavlink_fuzz.py, tests/test_mavlink_batch.py). Its own module so an edit
of the codec does not recompile the telemetry kernels (protocol.jit_cache)."""
from __future__ import annotations

from numba import njit


@njit(cache=True)
def x25(data, start, stop, extra):
    """CRC-16/MCRF4XX (MAVLink's X.25 checksum: init 0xFFFF, reflected, no final xor) of
    data[start:stop] (bytes, bytearray or a uint8 array), then the byte `extra` (a frame's
    CRC_EXTRA) unless it is negative."""
    crc = 0xFFFF
    last = stop + 1 if extra >= 0 else stop
    for k in range(start, last):
        b = data[k] if k < stop else extra
        tmp = (b ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def x25crc(data: bytes) -> int:
    """`x25` of all of `data` (no CRC_EXTRA)."""
    return x25(data, 0, len(data), -1)
