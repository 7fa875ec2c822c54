"""Autopilot link URLs, parsed and checked in one place (missions, `--connect`, `open_link`).

    memory://[name]                 in-process pipe (lockstep)
    udpin://host:port, udp://...    listen there;  udpout://host:port: send to a fixed address
    serial:///dev/DEVICE:BAUD       a serial port
    mavsdk+<MAVSDK url>             MAVSDK's own URL: udp/udpin/udpout/tcp/tcpin/tcpout://host:port,
                                    serial:///dev/DEVICE:BAUD

`parse_link_url(url)` returns a `LinkUrl` or raises ValueError with one line naming the URL and
what is wrong (unknown scheme, bad host, port outside 1..65535, device or baud rate not sane).
"""
from __future__ import annotations

import ipaddress
import re
from dataclasses import dataclass
from typing import Optional

PYMAVLINK_SCHEMES = ("memory", "udp", "udpin", "udpout", "serial")
MAVSDK_SCHEMES = ("udp", "udpin", "udpout", "tcp", "tcpin", "tcpout", "serial")
MAX_URL_CHARS = 512
MIN_BAUD, MAX_BAUD = 300, 12_000_000          # the slowest telemetry radios .. fast USB-serial adapters
_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")
_DEVICE = re.compile(r"^(/[A-Za-z0-9._+@-]+)+$|^COM[1-9][0-9]{0,2}$")
_MEMORY_NAME = re.compile(r"^[A-Za-z0-9._-]{0,64}$")


@dataclass(frozen=True)
class LinkUrl:
    url: str
    scheme: str                  # one of PYMAVLINK_SCHEMES, or MAVSDK_SCHEMES when mavsdk
    mavsdk: bool = False
    host: Optional[str] = None   # network schemes; "" means every address (udpin:// only)
    port: Optional[int] = None
    device: Optional[str] = None  # serial
    baud: Optional[int] = None


def _check_host(host: str, url: str) -> str:
    if host.startswith("[") and host.endswith("]"):
        try:
            return str(ipaddress.IPv6Address(host[1:-1]))
        except ValueError:
            raise ValueError(f"link URL {url!r}: {host!r} is not an IPv6 address") from None
    if re.fullmatch(r"[0-9.]+", host):
        try:
            return str(ipaddress.IPv4Address(host))
        except ValueError:
            raise ValueError(f"link URL {url!r}: {host!r} is not an IPv4 address") from None
    labels = host.rstrip(".").split(".")
    if len(host) > 253 or not all(_LABEL.match(x) for x in labels):
        raise ValueError(f"link URL {url!r}: {host!r} is not a valid host name")
    return host


def _host_port(rest: str, url: str, lowest_port: int) -> tuple[str, int]:
    hostport = rest.split("/", 1)[0]
    if "/" in rest and rest.split("/", 1)[1]:
        raise ValueError(f"link URL {url!r}: nothing may follow host:port")
    if "@" in hostport or "?" in hostport or "#" in hostport:
        raise ValueError(f"link URL {url!r}: expected host:port")
    host, sep, port = hostport.rpartition(":")
    if not sep:
        raise ValueError(f"link URL {url!r}: needs host:port")
    if not port.isdigit() or not port.isascii():
        raise ValueError(f"link URL {url!r}: port must be a number 1..65535, got {port!r}")
    if not lowest_port <= int(port) <= 65535:
        raise ValueError(f"link URL {url!r}: port must be {lowest_port}..65535, got {int(port)}")
    return (_check_host(host, url) if host else ""), int(port)


def _serial(rest: str, url: str) -> tuple[str, int]:
    device, sep, baud = rest.rpartition(":")
    if not sep or not device:
        raise ValueError(f"link URL {url!r}: must be serial:///dev/DEVICE:BAUD")
    if not _DEVICE.match(device) or "/../" in device + "/" or "/./" in device + "/":
        raise ValueError(f"link URL {url!r}: {device!r} is not a serial device path (/dev/...)")
    if not baud.isdigit() or not baud.isascii() or not MIN_BAUD <= int(baud) <= MAX_BAUD:
        raise ValueError(f"link URL {url!r}: baud rate must be a whole number {MIN_BAUD}..{MAX_BAUD}, got {baud!r}")
    return device, int(baud)


def parse_link_url(url: str, *, ephemeral_ok: bool = False) -> LinkUrl:
    """Parse and check an autopilot link URL; ValueError (one line) when it cannot work.
    `ephemeral_ok`: a listening URL may give port 0 (the OS picks one: tests, not missions)."""
    if not isinstance(url, str):
        raise ValueError(f"link URL must be text, got {type(url).__name__}")
    if len(url) > MAX_URL_CHARS:
        raise ValueError(f"link URL of {len(url)} characters (at most {MAX_URL_CHARS})")
    if any(ord(c) < 33 or ord(c) == 127 for c in url):
        raise ValueError(f"link URL {url!r}: no spaces or control characters allowed")
    mavsdk = url.startswith("mavsdk+")
    body = url[len("mavsdk+"):] if mavsdk else url
    scheme, sep, rest = body.partition("://")
    known = MAVSDK_SCHEMES if mavsdk else PYMAVLINK_SCHEMES
    if not sep or scheme not in known:
        kinds = ", ".join(f"{s}://" for s in known)
        raise ValueError(f"link URL {url!r}: unknown scheme {scheme if sep else body!r} "
                         f"(expected {'mavsdk+' if mavsdk else ''}{{{kinds}}}"
                         f"{'' if mavsdk else ' or mavsdk+...'})")
    if scheme == "memory":
        if not _MEMORY_NAME.match(rest):
            raise ValueError(f"link URL {url!r}: a memory:// name is letters, digits, '.', '_', '-' only")
        return LinkUrl(url, scheme)
    if scheme == "serial":
        device, baud = _serial(rest, url)
        return LinkUrl(url, scheme, mavsdk, device=device, baud=baud)
    listen = scheme in ("udp", "udpin", "tcpin")
    host, port = _host_port(rest, url, 0 if ephemeral_ok and listen else 1)
    if not host and not listen:
        raise ValueError(f"link URL {url!r}: {scheme}:// needs the remote host")
    return LinkUrl(url, scheme, mavsdk, host=host, port=port)
