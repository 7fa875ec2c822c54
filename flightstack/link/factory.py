"""`open_link(url, sysid)`: pick the AutopilotLink implementation from the connection URL.

    memory://[name]                 PymavlinkLink over the ByteTransport passed as `transport=`
                                    (lockstep: the simulator hands over its MemoryTransport end)
    udpin://host:port, udp://...    PymavlinkLink listening there (PX4 SITL offboard API: 14540 + i)
    udpout://host:port              PymavlinkLink sending to a fixed address
    serial:///dev/ttyUSB0:57600     PymavlinkLink on a serial port (pyserial)
    mavsdk+<MAVSDK url>             MavsdkLink, e.g. mavsdk+udpin://0.0.0.0:14540 (real time)
"""
from __future__ import annotations

from typing import Optional
from protocol.link_url import parse_link_url
from protocol.transport import ByteTransport

from .base import AutopilotLink
from .transport import SerialTransport, UdpListenTransport, UdpSendTransport


def _host_port(url: str) -> tuple[str, int]:
    u = parse_link_url(url, ephemeral_ok=True)
    return u.host or "0.0.0.0", int(u.port)


def _serial(url: str) -> tuple[str, int]:
    u = parse_link_url(url)
    return u.device, int(u.baud)


def open_link(url: str, sysid: int, *, transport: Optional[ByteTransport] = None, **kwargs) -> AutopilotLink:
    """Open robot `sysid`'s link to its autopilot. Extra keyword arguments go to the link class
    (PymavlinkLink: signing_key, command_timeout_s, rates_hz, ...; MavsdkLink: connect_timeout_s, ...)."""
    parse_link_url(url, ephemeral_ok=True)       # every URL checked the same way (missions, --connect, here)
    if url.startswith("mavsdk+"):
        if transport is not None:
            raise ValueError("transport= is only for memory:// links; MAVSDK does its own I/O")
        from .mavsdk_link import MavsdkLink   # the native library is loaded only when asked for
        return MavsdkLink(url[len("mavsdk+"):], sysid, **kwargs)
    from .pymavlink_link import PymavlinkLink
    scheme = url.split("://", 1)[0] if "://" in url else ""
    if scheme == "memory":
        if transport is None:
            raise ValueError("memory:// links need transport=<object with write(bytes) and read() -> bytes>")
        return PymavlinkLink(transport, sysid, **kwargs)
    if transport is not None:
        raise ValueError("transport= is only for memory:// links, not %r" % url)
    if scheme in ("udp", "udpin"):
        return PymavlinkLink(UdpListenTransport(*_host_port(url)), sysid, **kwargs)
    if scheme == "udpout":
        return PymavlinkLink(UdpSendTransport(*_host_port(url)), sysid, **kwargs)
    if scheme == "serial":
        return PymavlinkLink(SerialTransport(*_serial(url)), sysid, **kwargs)
    raise ValueError("unknown link URL %r (memory://, udpin://, udpout://, udp://, serial://, mavsdk+...)" % url)
