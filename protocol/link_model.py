"""A link model: what a real radio does to MAVLink packets, as a wrapper on any ByteTransport.

`ModelledLink(inner, params, seed=..., clock=...)` sits at one end of a link and impairs both
directions: what this end writes (uplink from a companion, say) and what it reads. A packet is one
MAVLink frame (a datagram or a write is split at frame boundaries, as a radio forwards frames).
Per direction and per packet, in this order:

1. radio queue (`bandwidth_bps`): packets leave one after the other at the radio's bit rate; a
   packet that does not fit in the `queue_bytes` still waiting is dropped (tail drop), so a link
   fed above its rate queues (delay grows up to queue_bytes * 8 / bandwidth_bps) and then drops;
2. loss on the air: independent (`loss`) or bursty (`burst`: Gilbert-Elliott, a good and a bad
   state with per-packet transitions p_enter / p_exit, loss `loss` in the good state and
   `loss_bad` in the bad one: stationary loss p_enter/(p_enter+p_exit) * loss_bad + ..., mean
   burst 1/p_exit packets when loss_bad = 1);
3. delay: latency_s + N(0, jitter_s) (clipped at 0), first in first out (jitter never reorders);
4. reordering: with probability `reorder` a packet is held `reorder_delay_s` longer, out of the
   FIFO: packets sent after it overtake it;
5. duplication: with probability `duplicate` the packet arrives twice.

Everything is decided when a packet enters the link, with the parameters then in force; a
`degrade(params)` (a mission event, a cut link) changes them for packets that enter after it, the
ones in flight still arrive. Time is `clock()`: simulated time in lockstep runs, the transport's
monotonic clock on real-time links; packets are delivered by the first read (or, for the outgoing
direction, read or write) at or after their due time. Random draws come from two `random.Random`
streams (one per direction) seeded from `seed`, so one seed is one sequence of losses. With no
parameters (`params=None`, nothing in flight) the wrapper passes bytes straight through.
"""
from __future__ import annotations

import heapq
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Optional

from .transport import ByteTransport

_MAGIC_V2, _MAGIC_V1 = 0xFD, 0xFE


def _check_probability(name: str, v: float) -> None:
    if not (math.isfinite(v) and 0.0 <= v <= 1.0):
        raise ValueError(f"{name} must be a probability in [0, 1], got {v!r}")


@dataclass(frozen=True)
class GilbertElliott:
    """Bursty loss: a two-state Markov chain stepped once per packet."""
    p_enter: float              # P(good -> bad) per packet
    p_exit: float               # P(bad -> good) per packet: mean burst length 1 / p_exit packets
    loss_bad: float = 1.0       # loss probability in the bad state

    def __post_init__(self):
        _check_probability("burst.p_enter", self.p_enter)
        _check_probability("burst.loss_bad", self.loss_bad)
        if not 0.0 < self.p_exit <= 1.0:
            raise ValueError(f"burst.p_exit must be in (0, 1], got {self.p_exit!r}")

    @property
    def bad_fraction(self) -> float:
        """Stationary probability of the bad state."""
        return self.p_enter / (self.p_enter + self.p_exit)


@dataclass(frozen=True)
class LinkParams:
    """One link's impairments (module docstring); all zero / None is a perfect link."""
    loss: float = 0.0
    burst: Optional[GilbertElliott] = None
    latency_s: float = 0.0
    jitter_s: float = 0.0
    reorder: float = 0.0
    reorder_delay_s: float = 0.05
    duplicate: float = 0.0
    bandwidth_bps: Optional[float] = None
    queue_bytes: int = 4096

    def __post_init__(self):
        for name in ("loss", "reorder", "duplicate"):
            _check_probability(name, getattr(self, name))
        for name in ("latency_s", "jitter_s", "reorder_delay_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if self.bandwidth_bps is not None and not (math.isfinite(self.bandwidth_bps) and self.bandwidth_bps > 0):
            raise ValueError(f"bandwidth_bps must be > 0, got {self.bandwidth_bps!r}")
        if self.queue_bytes < 1:
            raise ValueError(f"queue_bytes must be >= 1, got {self.queue_bytes!r}")

    @property
    def mean_loss(self) -> float:
        """Long-run fraction of packets lost on the air (queue drops not counted)."""
        if self.burst is None:
            return self.loss
        f = self.burst.bad_fraction
        return f * self.burst.loss_bad + (1.0 - f) * self.loss


CUT = LinkParams(loss=1.0)        # a lost link (mission link_loss): nothing gets through


def split_frames(data: bytes) -> list[bytes]:
    """Cut a byte string at MAVLink frame boundaries (v2 0xFD, v1 0xFE; bytes before a magic byte
    form a packet of their own; a frame cut short by the end is kept as it is)."""
    out, i, n = [], 0, len(data)
    while i < n:
        b = data[i]
        if b == _MAGIC_V2 and i + 3 <= n:
            size = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
        elif b == _MAGIC_V1 and i + 2 <= n:
            size = 8 + data[i + 1]
        else:
            j = [k for k in (data.find(b"\xfd", i + 1), data.find(b"\xfe", i + 1)) if k >= 0]
            size = (min(j) if j else n) - i
        out.append(data[i:i + size])
        i += size
    return out


@dataclass
class ChannelStats:
    """Counters of one direction (packets unless named bytes)."""
    sent: int = 0
    sent_bytes: int = 0
    queue_dropped: int = 0          # refused by a full radio queue
    lost: int = 0                   # lost on the air
    held: int = 0                   # held back for reordering
    duplicated: int = 0
    delivered: int = 0
    delivered_bytes: int = 0
    dropped_bytes: int = 0          # queue drops and air losses


class LinkChannel:
    """One direction of a modelled link: `send(t, packet)` enters it, `receive(t)` gives what has
    arrived by t, in arrival order (ties in sending order)."""

    def __init__(self, params: LinkParams, rng: random.Random):
        self.params = params
        self.rng = rng
        self.stats = ChannelStats()
        self.bad = False                    # Gilbert-Elliott state
        self.radio_free_t = -math.inf       # when the radio has sent everything queued so far
        self.last_due_t = -math.inf         # FIFO: nobody arrives before the previous packet
        self._heap: list[tuple[float, int, bytes]] = []
        self._seq = 0

    @property
    def in_flight(self) -> int:
        return len(self._heap)

    def next_due_t(self) -> float:
        return self._heap[0][0] if self._heap else math.inf

    def queued_bytes(self, t: float) -> float:
        """Bytes still waiting in the radio queue at t (0 without a bandwidth cap)."""
        bps = self.params.bandwidth_bps
        return 0.0 if bps is None else max(0.0, self.radio_free_t - t) * bps / 8.0

    def send(self, t: float, packet: bytes) -> None:
        p, s, rng = self.params, self.stats, self.rng
        n = len(packet)
        s.sent += 1
        s.sent_bytes += n
        depart = t
        if p.bandwidth_bps is not None:
            if self.queued_bytes(t) + n > p.queue_bytes:
                s.queue_dropped += 1
                s.dropped_bytes += n
                return
            self.radio_free_t = max(t, self.radio_free_t) + n * 8.0 / p.bandwidth_bps
            depart = self.radio_free_t          # its last bit is on the air
        if self._lost():
            s.lost += 1
            s.dropped_bytes += n
            return
        delay = p.latency_s
        if p.jitter_s > 0.0:
            delay = max(0.0, delay + rng.gauss(0.0, p.jitter_s))
        due = max(depart + delay, self.last_due_t)
        if p.reorder > 0.0 and rng.random() < p.reorder:
            s.held += 1
            due += p.reorder_delay_s
        else:
            self.last_due_t = due
        self._push(due, packet)
        if p.duplicate > 0.0 and rng.random() < p.duplicate:
            s.duplicated += 1
            self._push(due, packet)

    def _lost(self) -> bool:
        p, rng = self.params, self.rng
        q = p.loss
        if p.burst is not None:
            b = p.burst
            if self.bad:
                self.bad = rng.random() >= b.p_exit
            else:
                self.bad = rng.random() < b.p_enter
            if self.bad:
                q = b.loss_bad
        if q <= 0.0:
            return False
        return q >= 1.0 or rng.random() < q

    def _push(self, due: float, packet: bytes) -> None:
        heapq.heappush(self._heap, (due, self._seq, packet))
        self._seq += 1

    def receive(self, t: float, max_bytes: Optional[int] = None) -> list[bytes]:
        out, total, heap = [], 0, self._heap
        while heap and heap[0][0] <= t and (max_bytes is None or total < max_bytes):
            pkt = heapq.heappop(heap)[2]
            out.append(pkt)
            total += len(pkt)
        self.stats.delivered += len(out)
        self.stats.delivered_bytes += total
        return out


def link_rng(seed: int | str | Sequence[int | str], direction: str) -> random.Random:
    """The random stream of one direction ("tx" / "rx") of a link seeded by `seed` (str seeds are
    hashed by SHA-512 in `random`, independent of PYTHONHASHSEED)."""
    parts = seed if isinstance(seed, (list, tuple)) else (seed,)
    return random.Random("link:" + ":".join(map(str, parts)) + ":" + direction)


class ModelledLink:
    """A ByteTransport wrapper applying `LinkParams` both ways (module docstring). `degrade()` /
    `restore()` change the parameters for a while (nested degradations restore in any order);
    `open = False` cuts the link (CUT) and `open = True` ends that cut."""

    def __init__(self, inner: ByteTransport, params: Optional[LinkParams] = None, *,
                 seed: int | str | Sequence[int | str] = 0, clock: Callable[[], float] = time.monotonic):
        self.inner = inner
        self.base = params
        self.clock = clock
        self.tx = LinkChannel(params or LinkParams(), link_rng(seed, "tx"))    # what this end writes
        self.rx = LinkChannel(params or LinkParams(), link_rng(seed, "rx"))    # what this end reads
        self._degradations: list[tuple[int, LinkParams]] = []
        self._tokens = 0
        self._cut_token: Optional[int] = None
        self.params = params

    # ---- parameters ---------------------------------------------------------------------------
    def _apply(self) -> None:
        self.params = self._degradations[-1][1] if self._degradations else self.base
        self.tx.params = self.rx.params = self.params or LinkParams()

    def degrade(self, params: LinkParams) -> int:
        """Use `params` from now on until `restore(token)`; returns the token."""
        self._tokens += 1
        self._degradations.append((self._tokens, params))
        self._apply()
        return self._tokens

    def restore(self, token: int) -> None:
        self._degradations = [d for d in self._degradations if d[0] != token]
        self._apply()

    @property
    def open(self) -> bool:
        """False while cut (`open = False`)."""
        return self._cut_token is None

    @open.setter
    def open(self, value: bool) -> None:
        if not value and self._cut_token is None:
            self._cut_token = self.degrade(CUT)
        elif value and self._cut_token is not None:
            self.restore(self._cut_token)
            self._cut_token = None

    @property
    def dropped_bytes(self) -> int:
        """Bytes lost both ways (queue drops and air losses)."""
        return self.tx.stats.dropped_bytes + self.rx.stats.dropped_bytes

    def _passthrough(self, ch: LinkChannel) -> bool:
        return self.params is None and not ch._heap

    # ---- ByteTransport ------------------------------------------------------------------------
    def _flush_tx(self, t: float) -> None:
        for pkt in self.tx.receive(t):
            self.inner.write(pkt)

    def pump(self) -> None:
        """Hand the far end what this end sent that is due by now (a runner calls it before the
        far end reads, so a frame is not one tick late for want of a read or write here)."""
        if self.tx._heap:
            self._flush_tx(self.clock())

    def write(self, data: bytes) -> None:
        self.write_at(None, data)

    def write_at(self, t_s: Optional[float], data: bytes) -> None:
        """write() as if the clock read t_s (None: the clock): a runner that hands over a
        worker's writes after the tick they were made in (swarmlift/stacks.py)."""
        if self._passthrough(self.tx):
            self.inner.write(data)
            return
        t = self.clock() if t_s is None else t_s
        self._flush_tx(t)
        for pkt in split_frames(data):
            self.tx.send(t, pkt)
        self._flush_tx(t)

    def _arrive(self, t: float, chunks: list[bytes]) -> None:
        for chunk in chunks:
            for pkt in split_frames(chunk):
                self.rx.send(t, pkt)

    def read(self, max_bytes: Optional[int] = None) -> bytes:
        if self._passthrough(self.rx):
            if self.tx._heap:
                self._flush_tx(self.clock())
            return self.inner.read() if max_bytes is None else self.inner.read(max_bytes)
        t = self.clock()
        self._flush_tx(t)
        self._arrive(t, [self.inner.read()])
        return b"".join(self.rx.receive(t, max_bytes))

    def close(self) -> None:
        self.inner.close()


class ModelledDatagramLink(ModelledLink):
    """ModelledLink over a datagram transport (UDP): every delivered packet (one MAVLink frame) is
    its own datagram, so the reader still drops a frame cut short by its datagram."""

    def read_datagrams(self, max_bytes: Optional[int] = None) -> list[bytes]:
        if self._passthrough(self.rx):
            if self.tx._heap:
                self._flush_tx(self.clock())
            return self.inner.read_datagrams(max_bytes)
        t = self.clock()
        self._flush_tx(t)
        self._arrive(t, self.inner.read_datagrams(None))
        return self.rx.receive(t, max_bytes)

    def read(self, max_bytes: Optional[int] = None) -> bytes:
        return b"".join(self.read_datagrams(max_bytes))
