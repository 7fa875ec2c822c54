"""The byte-transport contract every MAVLink link runs over, and the in-memory transport.

    write(data: bytes) -> None                      # queue/send; never blocks for long, never raises
    read(max_bytes: int | None = None) -> bytes     # what has arrived (at most ~max_bytes); b"" if none
    close() -> None

Datagram boundaries are not preserved by `read()`: MAVLink is a byte stream to the parser.
`MemoryTransport.pair()` gives the two ends of a deterministic in-process pipe (no sockets, no
threads) that carries the same bytes a UDP or serial link would: lockstep flights use it between
each vehicle's endpoint and its flight stack.
"""
from __future__ import annotations

from collections import deque
from typing import Optional, Protocol, runtime_checkable


@runtime_checkable
class ByteTransport(Protocol):
    def write(self, data: bytes) -> None: ...

    def read(self, max_bytes: Optional[int] = None) -> bytes: ...

    def close(self) -> None: ...


class _ByteQueue:
    """FIFO of byte chunks with a capacity; writes beyond it are dropped and counted."""

    def __init__(self, capacity_bytes: int):
        self.capacity_bytes = int(capacity_bytes)
        self.chunks: deque[bytes] = deque()
        self.size = 0
        self.dropped_bytes = 0

    def push(self, data: bytes) -> None:
        if not data:
            return
        if self.size + len(data) > self.capacity_bytes:
            self.dropped_bytes += len(data)
            return
        self.chunks.append(bytes(data))
        self.size += len(data)

    def pop(self, max_bytes: Optional[int]) -> bytes:
        if max_bytes is None or max_bytes >= self.size:
            out = b"".join(self.chunks)
            self.chunks.clear()
            self.size = 0
            return out
        parts, total = [], 0
        while self.chunks and total < max_bytes:
            c = self.chunks.popleft()
            room = max_bytes - total
            if len(c) > room:            # split: MAVLink is a byte stream to the parser
                self.chunks.appendleft(c[room:])
                c = c[:room]
            parts.append(c)
            total += len(c)
        self.size -= total
        return b"".join(parts)


class MemoryTransport:
    """One end of an in-process, deterministic byte pipe (no sockets, no threads)."""

    def __init__(self, rx: _ByteQueue, tx: _ByteQueue, name: str = "memory"):
        self._rx, self._tx = rx, tx
        self.name = name
        self.closed = False

    @classmethod
    def pair(cls, capacity_bytes: int = 1 << 20) -> tuple["MemoryTransport", "MemoryTransport"]:
        """(vehicle end, peer end): what one writes, the other reads."""
        a, b = _ByteQueue(capacity_bytes), _ByteQueue(capacity_bytes)
        return cls(rx=a, tx=b, name="memory-vehicle"), cls(rx=b, tx=a, name="memory-peer")

    def write(self, data: bytes) -> None:
        if not self.closed:
            self._tx.push(data)

    def read(self, max_bytes: Optional[int] = None) -> bytes:
        return b"" if self.closed else self._rx.pop(max_bytes)

    @property
    def pending_bytes(self) -> int:
        """Bytes waiting to be read at this end."""
        return self._rx.size

    @property
    def dropped_bytes(self) -> int:
        """Bytes this end wrote that the pipe refused because the reader fell behind."""
        return self._tx.dropped_bytes

    def close(self) -> None:
        self.closed = True
