"""The simulated GNSS clock on a real PX4's companion link.

swarmlift's flight stacks share one swarm clock: SYSTEM_TIME.time_unix_usec, which a real
vehicle takes from GNSS and the PX4-style model sends as SIM_GNSS_EPOCH_UNIX_S + simulated time.
PX4 SITL fills it from the host's wall clock (HIL_GPS carries no UTC time), which in lockstep
neither matches simulated time nor is the same on two runs. `GnssClockTransport` sits on the
stack's UDP link to its PX4 and rewrites every SYSTEM_TIME frame from PX4 to the simulated GNSS
time (payload and CRC; the frame's header, sequence and other messages pass untouched). Signed
frames cannot be rewritten and pass unchanged. It also notes the GPS_GLOBAL_ORIGIN and
HOME_POSITION PX4 reports (Px4Swarm sets PX4's EKF origin to the mission's home and watches for
the echo, and boots PX4 until it has a home).
"""
from __future__ import annotations

import struct
from typing import Callable

from pymavlink.dialects.v20 import common as M

from protocol.constants import SIM_GNSS_EPOCH_UNIX_S
from protocol.wire import x25crc
from sim.px4.datagram_filter import DatagramFilter

_SYSTEM_TIME = M.MAVLINK_MSG_ID_SYSTEM_TIME
_CRC_EXTRA = M.MAVLink_system_time_message.crc_extra
_SIGNED = 0x01
_GPS_GLOBAL_ORIGIN = M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN
_HOME_POSITION = M.MAVLINK_MSG_ID_HOME_POSITION
_NOTED = (_GPS_GLOBAL_ORIGIN, _HOME_POSITION)      # the last payload of each is kept in `seen`


def rewrite_system_time(data: bytes, time_unix_us: int, seen: dict | None = None) -> bytes:
    """`data` (whole MAVLink 2 frames) with every unsigned SYSTEM_TIME's time_unix_usec set to
    time_unix_us. Anything that is not a complete MAVLink 2 frame is left as it is (from there on).
    `seen`, if given, gets the raw payload of each GPS_GLOBAL_ORIGIN / HOME_POSITION frame under its
    message id."""
    out, i, n = [], 0, len(data)
    while i < n:
        if data[i] != M.PROTOCOL_MARKER_V2 or i + 12 > n:
            out.append(data[i:])
            break
        plen, incompat = data[i + 1], data[i + 2]
        end = i + 10 + plen + 2 + (13 if incompat & _SIGNED else 0)
        if end > n:
            out.append(data[i:])
            break
        msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        if seen is not None and msgid in _NOTED:
            seen[msgid] = data[i + 10:i + 10 + plen]
        if msgid != _SYSTEM_TIME or incompat & _SIGNED:
            out.append(data[i:end])
        else:
            payload = bytearray(data[i + 10:i + 10 + plen].ljust(12, b"\0"))
            payload[0:8] = struct.pack("<Q", int(time_unix_us))
            body = bytes((data[i], 12)) + data[i + 2:i + 10] + bytes(payload)
            crc = x25crc(body[1:] + bytes((_CRC_EXTRA,)))
            out.append(body + struct.pack("<H", crc))
        i = end
    return b"".join(out)


class GnssClockTransport(DatagramFilter):
    """A datagram transport whose incoming SYSTEM_TIME frames carry `clock_s()` (simulated time)
    + SIM_GNSS_EPOCH_UNIX_S instead of PX4's wall clock."""

    def __init__(self, inner, clock_s: Callable[[], float], epoch_unix_s: float = SIM_GNSS_EPOCH_UNIX_S):
        super().__init__(inner)
        self.clock_s, self.epoch_unix_s = clock_s, epoch_unix_s
        self.seen: dict[int, bytes] = {}

    def origin_e7(self) -> tuple[int, int, int] | None:
        """(lat 1e-7 deg, lon 1e-7 deg, alt mm) of the last GPS_GLOBAL_ORIGIN PX4 sent, if any."""
        raw = self.seen.get(_GPS_GLOBAL_ORIGIN)
        if raw is None:
            return None
        return struct.unpack("<iii", raw.ljust(12, b"\0")[:12])

    def home_seen(self) -> bool:
        """PX4 has sent a HOME_POSITION (commander has a home: the vehicle may arm)."""
        return _HOME_POSITION in self.seen

    def _now_us(self) -> int:
        return int(round((self.epoch_unix_s + self.clock_s()) * 1e6))

    def read_datagrams(self, max_bytes: int | None = None) -> list[bytes]:
        now = self._now_us()
        return [rewrite_system_time(d, now, self.seen) for d in self.inner.read_datagrams(max_bytes)]
