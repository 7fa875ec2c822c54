"""Byte transports under the vehicle's MAVLink endpoint.

Both kinds carry the exact bytes pymavlink encodes, so a lockstep flight (MemoryTransport) and a
real-time SITL flight (UdpTransport) exercise the same encode/decode path.

The contract is `protocol.transport.ByteTransport`; the in-memory pipe is
`protocol.transport.MemoryTransport`.

UDP follows PX4 SITL's port scheme (one socket = one PX4 "mavlink instance"):

    offboard API:  vehicle i binds 14580+i and sends to 14540+i   (onboard rate profile)
    ground station: vehicle i binds 18570+i and sends to 14550     (normal rate profile)

Each socket starts by sending to (remote_host, remote_port) and, like PX4, switches to the
address of the first datagram it receives and keeps it.
"""
from __future__ import annotations

import socket
from dataclasses import dataclass
from typing import Optional, Protocol, runtime_checkable


_MAX_DATAGRAM = 65535


@runtime_checkable
class DatagramTransport(Protocol):
    """A `protocol.transport.ByteTransport` that can also keep datagram boundaries (UDP): the
    endpoint then drops a frame cut short by its datagram instead of letting it swallow the
    start of the next. A capability, not a requirement: byte streams (memory, serial) lack it."""
    def read_datagrams(self, max_bytes: Optional[int] = None) -> list[bytes]: ...


@dataclass(frozen=True)
class Px4SitlPorts:
    """UDP ports of vehicle i (index from 0). With base_port 14540 these are PX4 SITL's."""
    offboard_remote: int    # 14540 + i: where the offboard API (MAVSDK, companion) listens
    offboard_local: int     # 14580 + i: the vehicle's own socket for that link
    gcs_remote: int         # 14550: where ground stations listen
    gcs_local: int          # 18570 + i: the vehicle's own socket for the GCS link
    sensor: int             # 15540 + i: swarmlift sitl sends SensorFrame JSON datagrams here


def px4_sitl_ports(i: int, base_port: int = 14540, gcs_port: Optional[int] = None) -> Px4SitlPorts:
    """Ports of vehicle i relative to `base_port` (PX4's offsets: +40 local, +10 GCS, +4030 GCS
    local; swarmlift's sensor port is +1000). `gcs_port` overrides base_port + 10."""
    return Px4SitlPorts(offboard_remote=base_port + i, offboard_local=base_port + 40 + i,
                        gcs_remote=base_port + 10 if gcs_port is None else gcs_port,
                        gcs_local=base_port + 4030 + i, sensor=base_port + 1000 + i)


def check_port_plan(n: int, base_port: int = 14540, gcs_port: Optional[int] = None) -> None:
    """Raise ValueError with a clear message if n vehicles' ports overlap or leave 1..65535.
    (PX4 SITL has the same limit: vehicle 10's offboard port 14550 is the GCS port.)"""
    used: dict[int, str] = {}
    for i in range(n):
        p = px4_sitl_ports(i, base_port, gcs_port)
        for name, port in (("offboard", p.offboard_remote), ("offboard local", p.offboard_local),
                           ("gcs local", p.gcs_local), ("sensor", p.sensor)):
            if not 0 < port < 65536:
                raise ValueError(f"vehicle {i + 1}: {name} port {port} out of range; lower --base-port")
            if port in used or port == p.gcs_remote:
                other = used.get(port, "the GCS port")
                raise ValueError(f"vehicle {i + 1}: {name} port {port} collides with {other}; "
                                 f"with {n} vehicles move the GCS port (--gcs-port) or the base port")
            used[port] = f"vehicle {i + 1} {name}"


class UdpTransport:
    """One non-blocking UDP socket bound to (bind, local_port), sending to the learned peer or,
    until a datagram arrives, to (remote_host, remote_port)."""

    def __init__(self, local_port: int, remote_port: int, *, bind: str = "127.0.0.1",
                 remote_host: Optional[str] = None, name: str = "udp"):
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((bind, local_port))
        self.sock.setblocking(False)
        if remote_host is None:
            remote_host = "127.0.0.1" if bind in ("0.0.0.0", "") else bind
        self.default_peer = (remote_host, int(remote_port))
        self.peer: Optional[tuple[str, int]] = None     # learned from the first datagram
        self.rx_bytes = self.tx_bytes = self.tx_errors = self.rx_datagrams = 0

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    @property
    def destination(self) -> tuple[str, int]:
        return self.peer if self.peer is not None else self.default_peer

    def write(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.destination)
            self.tx_bytes += len(data)
        except OSError:                  # nobody listening (ECONNREFUSED), buffer full, closed
            self.tx_errors += 1

    def read(self, max_bytes: Optional[int] = None) -> bytes:
        """Whole datagrams until none is left or max_bytes is reached (the rest stays queued in
        the kernel, which drops the excess of a flood: it cannot stall the caller)."""
        return b"".join(self.read_datagrams(max_bytes))

    def read_datagrams(self, max_bytes: Optional[int] = None) -> list[bytes]:
        """Like `read`, keeping datagram boundaries (a MAVLink frame never spans two datagrams,
        so the endpoint drops a partial frame at the end of one instead of letting it swallow
        the start of the next)."""
        chunks, total = [], 0
        while max_bytes is None or total < max_bytes:
            try:
                data, addr = self.sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:              # ICMP errors surfaced by Linux, closed socket
                break
            if self.peer is None:
                self.peer = addr
            self.rx_datagrams += 1
            chunks.append(data)
            total += len(data)
        self.rx_bytes += total
        return chunks

    def close(self) -> None:
        self.sock.close()
