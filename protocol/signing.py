"""MAVLink 2 message signing that a frame without the key cannot lock out or replay past, and
the secret key's loading. Both ends use it (sim/mavlink's vehicle, flightstack/link's companion).

Signing (MAVLink 2 signing specification): a signed frame carries link id, a 48-bit timestamp in
10 us units since 2015-01-01 and the first 6 bytes of SHA-256(key + header + payload + CRC +
link id + timestamp). A receiver keeps, per signing stream (link id, system id, component id of
the frame, whatever socket it arrives on), the newest timestamp it accepted and refuses anything
not newer; a stream it has not seen is accepted if its timestamp is at most one minute behind
the receiver's own clock (the "new stream" rule).

`SigningStreams` is that state for one MAVLink system, shared by all its links, and checks the
signature FIRST: only a correctly signed frame may record a stream timestamp or move the clock.
pymavlink 2.4.50's `MAVLink.check_signature` records the stream timestamp before it compares the
signature, so one forged frame with a later timestamp (2^48 - 1 at worst) locks the real sender
out; `VerifiedMAVLink` overrides that method in the project (the installed library is not patched).
"""
from __future__ import annotations

import hashlib
import hmac
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Optional

from pymavlink.dialects.v20 import common as M

KEY_BYTES = 32
KEY_ENV = "SWARMLIFT_SIGNING_KEY"        # 64 hex digits
NEW_STREAM_WINDOW = 60 * 100_000         # one minute in signing-timestamp units (10 us)
MAX_TIMESTAMP = 2 ** 48 - 1
_SIG_LEN = M.MAVLINK_SIGNATURE_BLOCK_LEN  # link id (1) + timestamp (6) + signature (6)
_TS = struct.Struct("<IH")


KEY_FILE_MAX_BYTES = 4096     # 64 hex digits with comments/whitespace fit many times over


def parse_key(text: str, source: str = "signing key") -> bytes:
    """32 bytes from 64 hex digits (whitespace ignored). Errors name `source` and the length,
    never the text."""
    digits = "".join(text.split())
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        raise ValueError(f"{source}: not hex digits (a MAVLink 2 signing key is 64 hex digits)") from None
    if len(key) != KEY_BYTES:
        raise ValueError(f"{source}: {len(digits)} hex digits, a MAVLink 2 signing key has 64 (32 bytes)")
    return key


def load_key(path: Optional[str] = None, *, environ: Optional[Mapping[str, str]] = None,
             var: str = KEY_ENV) -> Optional[bytes]:
    """The signing key from file `path` (32 raw bytes, or 64 hex digits as text), else from the
    environment variable `var` (64 hex digits), else None (unsigned). The key is never printed:
    errors say where it came from and what is wrong with its length or format only."""
    if path is not None:
        try:
            with open(path, "rb") as f:             # bounded: a key file is tiny (never /dev/zero)
                raw = f.read(KEY_FILE_MAX_BYTES + 1)
        except (OSError, ValueError) as err:        # ValueError: a NUL in the path
            raise ValueError(f"signing key file {path!r}: {getattr(err, 'strerror', None) or err}") from None
        if len(raw) > KEY_FILE_MAX_BYTES:
            raise ValueError(f"signing key file {path}: more than {KEY_FILE_MAX_BYTES} bytes, "
                             f"neither 32 raw bytes nor 64 hex digits")
        if len(raw) == KEY_BYTES:
            return raw
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            raise ValueError(f"signing key file {path}: {len(raw)} bytes, neither 32 raw bytes "
                             f"nor 64 hex digits") from None
        return parse_key(text, f"signing key file {path}")
    env = os.environ if environ is None else environ
    text = env.get(var)
    if text is None or not text.strip():
        return None
    return parse_key(text, f"environment variable {var}")


def key_id(key: bytes) -> str:
    """8 hex digits that identify a key without revealing it (SHA-256 of a label and the key),
    to check that both ends were given the same one."""
    return hashlib.sha256(b"swarmlift key id\0" + bytes(key)).hexdigest()[:8]


def is_disable_key(key: bytes, initial_timestamp: int) -> bool:
    """SETUP_SIGNING with an all-zero key and timestamp 0 switches signing off (spec)."""
    return initial_timestamp == 0 and not any(key)


@dataclass
class SigningCounts:
    accepted: int = 0
    bad_signature: int = 0      # wrong key, tampered, or no key at all in a signed block
    replayed: int = 0           # timestamp not newer than the stream's last accepted one
    too_old: int = 0            # new stream more than NEW_STREAM_WINDOW behind our clock


class SigningStreams:
    """Replay state of one MAVLink system: the last accepted timestamp of every signing stream
    (link id, system, component) and the system's clock (its own time, raised to every accepted
    timestamp), shared by all the system's links."""

    def __init__(self, key: bytes, clock: int = 0):
        if len(key) != KEY_BYTES:
            raise ValueError(f"MAVLink 2 signing key must be {KEY_BYTES} bytes, got {len(key)}")
        self.key = bytes(key)
        self.clock = int(clock)
        self.last: dict[tuple[int, int, int], int] = {}
        self.counts = SigningCounts()

    def advance(self, timestamp: int) -> None:
        """Our own clock moved on (simulated or wall time)."""
        if timestamp > self.clock:
            self.clock = int(timestamp)

    def rekey(self, key: bytes, clock: int) -> None:
        """A new key (SETUP_SIGNING): streams of the old key are forgotten."""
        if len(key) != KEY_BYTES:
            raise ValueError(f"MAVLink 2 signing key must be {KEY_BYTES} bytes, got {len(key)}")
        self.key = bytes(key)
        self.last.clear()
        self.advance(clock)

    def verify(self, frame: bytes, src_system: int, src_component: int) -> bool:
        """True if `frame` (a whole signed MAVLink 2 frame, CRC already checked) is correctly
        signed and newer than its stream; only then is the stream's timestamp recorded."""
        if len(frame) < 12 + _SIG_LEN:
            self.counts.bad_signature += 1
            return False
        expected = hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(frame[-6:])):
            self.counts.bad_signature += 1
            return False
        lo, hi = _TS.unpack_from(frame, len(frame) - 12)
        timestamp = lo | hi << 32
        stream = (frame[-13], src_system, src_component)
        last = self.last.get(stream)
        if last is not None:
            if timestamp <= last:
                self.counts.replayed += 1
                return False
        elif timestamp + NEW_STREAM_WINDOW < self.clock:
            self.counts.too_old += 1
            return False
        self.last[stream] = timestamp
        self.advance(timestamp)
        self.counts.accepted += 1
        return True


class VerifiedMAVLink(M.MAVLink):
    """pymavlink's MAVLink with `check_signature` replaced by `SigningStreams.verify` (signature
    first, shared replay state). Unsigned it behaves exactly as MAVLink; a key set directly on
    `signing.secret_key` gets a private SigningStreams at the first signed frame."""

    streams: Optional[SigningStreams] = None

    def use_signing(self, streams: Optional[SigningStreams], link_id: int = 0,
                    allow_unsigned: Optional[Callable[[int], bool]] = None) -> None:
        """Sign outgoing frames with `streams.key` and accept only verified incoming ones (plus
        the message ids `allow_unsigned` admits); None switches signing off."""
        s = self.signing
        self.streams = streams
        if streams is None:
            s.secret_key, s.sign_outgoing, s.allow_unsigned_callback = None, False, None
            return
        s.secret_key, s.sign_outgoing, s.link_id = streams.key, True, int(link_id)
        s.allow_unsigned_callback = None if allow_unsigned is None else (lambda _mav, msg_id: allow_unsigned(msg_id))
        self.sync_clock()

    def sync_clock(self) -> None:
        """Outgoing timestamps continue from max(this link's last one, the shared clock)."""
        streams = self.streams
        if streams is not None and self.signing.timestamp < streams.clock:
            self.signing.timestamp = streams.clock

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        streams = self.streams
        if streams is None:
            streams = self.streams = SigningStreams(self.signing.secret_key, self.signing.timestamp)
        if self.signing.secret_key != streams.key:
            return False
        streams.advance(self.signing.timestamp)
        if not streams.verify(msgbuf, srcSystem, srcComponent):
            return False
        self.sync_clock()          # as pymavlink: we next send with max(ours, the accepted one)
        return True


def open_to_network(host: str) -> bool:
    """A bind or listen address that other hosts can reach (anything but loopback)."""
    h = (host or "").strip().lower()
    return not (h == "localhost" or h.startswith("127.") or h in ("::1", "[::1]"))


def exposure_warning(host: str, signed: bool, what: str = "MAVLink link") -> Optional[str]:
    """The warning to print when a link binds/listens on `host` reachable from the network, or
    None on loopback."""
    if not open_to_network(host):
        return None
    where = f"warning: {what} on {host or '0.0.0.0'}:"
    if signed:
        return f"{where} reachable from the network; signed, so only holders of the key can command"
    return (f"{where} open to the network and unsigned; anyone who can reach it can command "
            f"the vehicle (set a signing key)")
