"""A per-tick MAVLink barrier on a real PX4's offboard link (lockstep).

PX4's MAVLink receive thread reads the stack's UDP datagrams whenever the OS runs it, not in step
with the lockstep clock, so which PX4 control step first uses a setpoint written at control tick
k depended on thread scheduling. `TimesyncBarrier` sits between the UDP socket and the rest of
the link: `request()` writes a TIMESYNC request (tc1 = 0, ts1 = a negative token no flight stack
uses: stacks stamp ts1 with their clock, >= 0) after the stacks' writes, and `wait()` reads until
PX4's echo of that token has come back. PX4 handles a link's datagrams in order and answers a
TIMESYNC request from the receive thread itself, so the echo means every setpoint written before
it has been published inside PX4 before the next sensor step. Datagrams read while waiting are
kept for the stack's next read; the barrier's own echoes are cut out of them.
"""
from __future__ import annotations

import select
import time

from pymavlink.dialects.v20 import common as M

from protocol.wire import decode, scan
from sim.px4.bridge import Px4LinkError
from sim.px4.datagram_filter import DatagramFilter

_TIMESYNC = M.MAVLINK_MSG_ID_TIMESYNC
BARRIER_SENDER_SYSID = 254       # the simulator's own messages (not a robot's id)


def strip_barrier_echoes(data: bytes) -> tuple[bytes, set[int]]:
    """`data` without PX4's echoes of barrier requests (TIMESYNC, tc1 != 0, ts1 < 0), and the
    tokens (ts1) of the echoes cut out. Bytes the scanner cannot read are kept as they are."""
    frames, stop = scan(data)
    tokens: set[int] = set()
    keep, pos = [], 0
    for f in frames:
        if f.msg_id != _TIMESYNC:
            continue
        m = decode(data, f)
        if m.tc1 != 0 and m.ts1 < 0:
            start = f.start - 10
            keep.append(data[pos:start])
            pos = f.start + f.length + 2
            tokens.add(int(m.ts1))
    if not tokens:
        return data, tokens
    keep.append(data[pos:])
    return b"".join(keep), tokens


class TimesyncBarrier(DatagramFilter):
    """A datagram transport over `inner` (a UdpTransport) with `request()` / `wait()` (see the
    module docstring). Counts: `syncs` echoes awaited and received, `timeouts` waits given up."""

    def __init__(self, inner):
        super().__init__(inner)
        self._mav = M.MAVLink(None, srcSystem=BARRIER_SENDER_SYSID, srcComponent=M.MAV_COMP_ID_MISSIONPLANNER)
        self._held: list[bytes] = []
        self._token = 0
        self._pending: int | None = None
        self.syncs = self.timeouts = 0

    def request(self) -> None:
        """Write one TIMESYNC request behind everything written so far."""
        self._token -= 1
        self._pending = self._token
        self.inner.write(self._mav.timesync_encode(0, self._token).pack(self._mav))

    def wait(self, deadline: float) -> bool:
        """Read until the echo of the last request (True) or the wall-clock `deadline`
        (time.monotonic(); False, counted in `timeouts`)."""
        if self._pending is None:
            return True
        while True:
            if self._take(self.inner.read_datagrams()):
                self._pending = None
                self.syncs += 1
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                self._pending = None
                self.timeouts += 1
                return False
            select.select([self.inner.sock], [], [], left)

    def _take(self, datagrams: list[bytes]) -> bool:
        got = False
        for d in datagrams:
            rest, tokens = strip_barrier_echoes(d)
            got = got or self._pending in tokens
            if rest:
                self._held.append(rest)
        return got

    def read_datagrams(self, max_bytes: int | None = None) -> list[bytes]:
        self._take(self.inner.read_datagrams(max_bytes))
        out, self._held = self._held, []
        return out


def sync_all(barriers: list[TimesyncBarrier], timeout_s: float, names: list[str], t_s: float) -> None:
    """One barrier round: a request on every link, then each echo awaited until `timeout_s` of wall
    time from now. A link whose echo did not come back raises Px4LinkError naming it (`names[i]`),
    the simulated time `t_s` and that link's counts: a barrier that gives up has not ordered that
    tick's setpoints, so the flight is no longer the lockstep one it was asked to be."""
    for b in barriers:
        b.request()
    deadline = time.monotonic() + timeout_s
    late = [i for i, b in enumerate(barriers) if not b.wait(deadline)]
    if late:
        raise Px4LinkError(f"TIMESYNC barrier at t={t_s:.3f} s: no echo within {timeout_s:g} s of wall time from "
                           + ", ".join(f"{names[i]} ({barriers[i].syncs} echoes, {barriers[i].timeouts} time-outs "
                                       "so far)" for i in late))
