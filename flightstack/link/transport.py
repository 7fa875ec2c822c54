"""Byte transports the pymavlink link runs over.

The contract is `protocol.transport.ByteTransport` (lockstep runs use
`protocol.transport.MemoryTransport`); the classes below are the real-I/O ones (non-blocking UDP
and serial).
"""
from __future__ import annotations

import socket
import time
from typing import Optional


_MAX_DATAGRAM = 65535


PEER_SILENT_S = 5.0     # a listening link re-learns its peer only after the old one fell silent this long


class UdpListenTransport:
    """udpin://host:port - bind locally and answer the first sender (PX4 SITL sends its
    offboard-API stream to 14540 + i; a real companion listens there). Like the vehicle side,
    the peer is kept: a stray or hostile datagram from another address is read (the parser judges
    it) but never diverts the replies; a new peer is learned once the old one has been silent for
    PEER_SILENT_S (an autopilot restarted on another port)."""

    def __init__(self, host: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.peer: Optional[tuple[str, int]] = None
        self._peer_heard_s = -float("inf")   # monotonic time the peer last sent (real I/O only)
        self.dropped_writes = 0         # writes before any peer was heard (nowhere to send)

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def read(self) -> bytes:
        chunks = []
        while True:
            try:
                data, addr = self.sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:             # e.g. ICMP port unreachable surfaced as ECONNREFUSED
                break
            now = time.monotonic()
            if self.peer is None or addr == self.peer or now - self._peer_heard_s > PEER_SILENT_S:
                self.peer, self._peer_heard_s = addr, now
            chunks.append(data)
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        if self.peer is None:
            self.dropped_writes += 1
            return
        try:
            self.sock.sendto(data, self.peer)
        except (BlockingIOError, InterruptedError, OSError):
            self.dropped_writes += 1

    def close(self) -> None:
        self.sock.close()


class UdpSendTransport(UdpListenTransport):
    """udpout://host:port - send to a fixed address from an ephemeral local port, read replies."""

    def __init__(self, host: str, port: int):
        super().__init__("0.0.0.0", 0)
        self.target = (host, port)
        self.peer = self.target

    def read(self) -> bytes:
        data = super().read()
        self.peer = self.target         # never re-target: the autopilot's address is fixed
        return data


class SerialTransport:
    """serial:///dev/ttyUSB0:57600 - pyserial port opened non-blocking (timeout 0)."""

    def __init__(self, device: str, baud: int):
        try:
            import serial  # pyserial, only needed for a wired autopilot
        except ImportError as exc:  # pragma: no cover - depends on the machine
            raise RuntimeError("serial:// links need pyserial (pip install pyserial)") from exc
        self.port = serial.Serial(device, baudrate=baud, timeout=0, write_timeout=0)

    def read(self) -> bytes:
        try:
            n = self.port.in_waiting
            return self.port.read(n) if n else b""
        except Exception:               # unplugged cable: report nothing rather than crash the stack
            return b""

    def write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except Exception:
            pass

    def close(self) -> None:
        self.port.close()
