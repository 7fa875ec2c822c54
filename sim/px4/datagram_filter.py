"""The shape shared by the transports the PX4 swarm puts in front of a stack's UDP link: each
rewrites or takes what it reads; read() joins the datagrams; write and close pass through."""
from __future__ import annotations


class DatagramFilter:
    """A datagram transport over `inner`; subclasses override `read_datagrams`."""

    def __init__(self, inner):
        self.inner = inner

    def read_datagrams(self, max_bytes: int | None = None) -> list[bytes]:
        return self.inner.read_datagrams(max_bytes)

    def read(self, max_bytes: int | None = None) -> bytes:
        return b"".join(self.read_datagrams(max_bytes))

    def write(self, data: bytes) -> None:
        self.inner.write(data)

    def close(self) -> None:
        self.inner.close()
