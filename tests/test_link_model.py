"""The link model (protocol/link_model.py) measured on both transports: in-memory pipes and UDP
loopback sockets, each direction. Packets are stand-in MAVLink 2 frames (100 bytes) carrying a
sequence number; the clock is a test clock stepped by hand, so every figure is deterministic."""
from __future__ import annotations

import math
import select

import numpy as np
import pytest

from mission.loader import MissionError, parse_mission
from protocol.link_model import (
    CUT,
    GilbertElliott,
    LinkParams,
    ModelledDatagramLink,
    ModelledLink,
    split_frames,
)
from protocol.transport import MemoryTransport
from sim.mavlink.transport import UdpTransport
from sim.swarm_events import MissionEvents

FRAME_BYTES = 100


def frame(seq: int) -> bytes:
    """A MAVLink 2-shaped frame (magic, payload length 88, ...) with `seq` in its payload."""
    body = bytearray(FRAME_BYTES)
    body[0], body[1] = 0xFD, FRAME_BYTES - 12
    body[10:14] = seq.to_bytes(4, "little")
    return bytes(body)


def seq_of(f: bytes) -> int:
    return int.from_bytes(f[10:14], "little")


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Bench:
    """One modelled end (`near`) and one raw end (`far`) of a memory pipe or a UDP socket pair.
    direction "tx": near writes, far reads; "rx": far writes, near reads."""

    def __init__(self, kind: str, direction: str, params: LinkParams, seed=1):
        self.kind, self.direction, self.clock = kind, direction, Clock()
        if kind == "memory":
            far, inner = MemoryTransport.pair()
            self.near = ModelledLink(inner, params, seed=seed, clock=self.clock)
        else:
            inner = UdpTransport(0, 9, name="near")
            far = UdpTransport(0, inner.local_port, name="far")
            inner.default_peer = ("127.0.0.1", far.local_port)
            self.near = ModelledDatagramLink(inner, params, seed=seed, clock=self.clock)
        self.far = far
        self.arrivals: list[tuple[int, float]] = []       # (seq, arrival time)
        self._got_far = 0

    def send(self, seq: int) -> None:
        if self.direction == "tx":
            self.near.write(frame(seq))
        else:
            self.far.write(frame(seq))
            if self.kind == "udp":   # in the near socket before the near end reads (loopback)
                select.select([self.near.inner.sock], [], [], 1.0)

    def receive(self) -> None:
        if self.direction == "tx":
            self.near.pump()
            want = self.near.tx.stats.delivered - self._got_far
            data = b""
            while want > 0:
                if self.kind == "udp":
                    select.select([self.far.sock], [], [], 1.0)
                chunk = self.far.read()
                data += chunk
                want -= len(split_frames(chunk))
            self._got_far = self.near.tx.stats.delivered
        else:
            data = self.near.read()
        self.arrivals += [(seq_of(f), self.clock.t) for f in split_frames(data)]

    def run(self, n: int, every_s: float, step_s: float, tail_s: float = 1.0) -> list[tuple[int, float]]:
        """Send n frames every `every_s` (frame i at i * every_s), reading every `step_s`."""
        per = max(1, round(every_s / step_s))
        steps = n * per + round(tail_s / step_s)
        for k in range(steps):
            self.clock.t = k * step_s
            if k % per == 0 and k // per < n:
                self.send(k // per)
            self.receive()
        return self.arrivals

    def stats(self):
        return self.near.tx.stats if self.direction == "tx" else self.near.rx.stats

    def close(self):
        self.near.close()
        self.far.close()


@pytest.fixture(params=[("memory", "tx"), ("memory", "rx"), ("udp", "tx"), ("udp", "rx")],
                ids=["memory-tx", "memory-rx", "udp-tx", "udp-rx"])
def bench(request):
    made = []

    def make(params: LinkParams, seed=1) -> Bench:
        b = Bench(*request.param, params, seed)
        made.append(b)
        return b
    yield make
    for b in made:
        b.close()


def binomial_ok(k: int, n: int, p: float, z: float = 3.5) -> bool:
    return abs(k / n - p) <= z * math.sqrt(p * (1 - p) / n)


def test_independent_loss_rate_within_the_binomial_interval(bench):
    n, p = 3000, 0.2
    b = bench(LinkParams(loss=p))
    got = b.run(n, every_s=0.01, step_s=0.01, tail_s=0.02)
    lost = n - len(got)
    assert binomial_ok(lost, n, p), lost / n
    assert b.stats().lost == lost and sorted(s for s, _ in got) == [s for s, _ in got]   # order kept
    assert all(t == pytest.approx(s * 0.01) for s, t in got)                                # no delay


def test_gilbert_elliott_bursts_have_the_set_length_and_rate(bench):
    n = 6000
    ge = GilbertElliott(p_enter=0.02, p_exit=0.25, loss_bad=1.0)
    b = bench(LinkParams(burst=ge))
    got = {s for s, _ in b.run(n, every_s=0.01, step_s=0.01, tail_s=0.02)}
    lost = np.array([s not in got for s in range(n)])
    runs, run = [], 0
    for x in lost:
        if x:
            run += 1
        elif run:
            runs.append(run)
            run = 0
    rate = lost.mean()
    assert rate == pytest.approx(ge.bad_fraction, abs=0.025)              # 0.074 stationary
    assert np.mean(runs) == pytest.approx(1 / ge.p_exit, rel=0.2)          # mean burst 4 frames
    assert max(runs) >= 10                                                # geometric tail, not i.i.d.
    # i.i.d. loss at the same rate gives bursts of 1 / (1 - 0.074) = 1.08 frames on average
    assert np.mean(runs) > 3.0


def test_latency_mean_and_jitter_fifo(bench):
    b = bench(LinkParams(latency_s=0.1, jitter_s=0.02))
    n = 300
    got = b.run(n, every_s=0.1, step_s=0.001, tail_s=0.3)
    assert len(got) == n and [s for s, _ in got] == list(range(n))      # FIFO: jitter never reorders
    delay = np.array([t - s * 0.1 for s, t in got])
    assert delay.mean() == pytest.approx(0.1, abs=0.004)      # + 0.5 ms mean read quantisation
    assert delay.std() == pytest.approx(0.02, abs=0.004)
    assert delay.min() >= 0.0


def test_duplication_and_reordering_counts(bench):
    n = 2000
    b = bench(LinkParams(duplicate=0.1, reorder=0.05, reorder_delay_s=0.05))
    got = b.run(n, every_s=0.01, step_s=0.01, tail_s=0.1)
    seqs = [s for s, _ in got]
    dups = len(seqs) - len(set(seqs))
    assert set(seqs) == set(range(n))
    assert binomial_ok(dups, n, 0.1) and dups == b.stats().duplicated
    # a held frame is overtaken by the frames sent in the next 50 ms: each is delivered after a
    # frame sent later than it
    firsts: dict[int, int] = {}
    for pos, s in enumerate(seqs):
        firsts.setdefault(s, pos)
    order = sorted(firsts, key=firsts.get)
    overtaken = sum(1 for i, s in enumerate(order) if i and s < max(order[:i]))
    assert binomial_ok(b.stats().held, n, 0.05)
    assert overtaken == b.stats().held


def test_bandwidth_cap_limits_throughput_and_queues(bench):
    bps = 57600.0
    # offered 2x the radio's rate: 144 frames/s of 100 bytes = 115.2 kbit/s, for 4 s
    b = bench(LinkParams(bandwidth_bps=bps, queue_bytes=2000))
    every = 1.0 / 144
    got = b.run(576, every_s=every, step_s=every, tail_s=1.0)
    t = np.array([t for _, t in got])
    seqs = np.array([s for s, _ in got])
    window = (t >= 1.0) & (t < 4.0)
    rate_bps = window.sum() * FRAME_BYTES * 8 / 3.0
    assert rate_bps <= bps * 1.01 and rate_bps >= bps * 0.9                # delivered at the cap
    assert b.stats().queue_dropped > 0 and binomial_ok(b.stats().queue_dropped, 576, 0.5, z=5)
    delay = t - seqs * every
    assert delay[-1] > 5 * delay[0]                                        # queueing delay grew
    assert delay.max() <= 2000 * 8 / bps + 2 * FRAME_BYTES * 8 / bps + every   # bounded by the queue
    # under the cap (half the rate): nothing dropped, delay = air time of one frame
    b2 = bench(LinkParams(bandwidth_bps=bps, queue_bytes=2000))
    got2 = b2.run(200, every_s=4 * every, step_s=every / 4, tail_s=0.2)
    assert len(got2) == 200 and b2.stats().queue_dropped == 0
    d2 = np.array([t - s * 4 * every for s, t in got2])
    assert d2.max() <= FRAME_BYTES * 8 / bps + every / 4 + 1e-9


def test_same_seed_same_losses_other_seed_other_losses():
    def delivered(seed):
        b = Bench("memory", "tx", LinkParams(loss=0.3, jitter_s=0.01, latency_s=0.02), seed=seed)
        return b.run(500, every_s=0.01, step_s=0.005)
    assert delivered(("mission", 7, 1)) == delivered(("mission", 7, 1))
    assert delivered(("mission", 7, 1)) != delivered(("mission", 7, 2))


def test_no_model_passes_bytes_through_and_a_cut_drops_both_ways():
    veh, comp = MemoryTransport.pair()
    link = ModelledLink(comp, None, clock=Clock())
    link.write(b"\x01\x02garbage")                    # not even MAVLink: passed as it is
    assert veh.read() == b"\x01\x02garbage"
    veh.write(frame(1))
    assert link.read() == frame(1)
    link.open = False
    assert link.params == CUT and not link.open
    link.write(frame(2))
    veh.write(frame(3))
    assert link.read() == b"" and veh.read() == b"" and link.dropped_bytes == 2 * FRAME_BYTES
    link.open = True
    veh.write(frame(4))
    assert link.read() == frame(4) and link.params is None


def test_degrade_event_applies_a_model_for_its_duration_and_link_loss_nests():
    m = parse_mission({
        "name": "t", "payload": {"mass_kg": 1.0}, "robots": {"count": 2},
        "events": [{"type": "link_degrade", "t_s": 1.0, "robot": 2, "duration_s": 3.0,
                    "link_model": {"loss": 0.5, "latency_s": 0.2}},
                   {"type": "link_loss", "t_s": 2.0, "robot": 2, "duration_s": 1.0}]})
    clock = Clock()
    gates = [ModelledLink(MemoryTransport.pair()[1], None, clock=clock) for _ in range(2)]
    ev = MissionEvents(m.events, None, gates)
    seen = []
    for t in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0):
        ev.update(t)
        seen.append(gates[1].params)
    deg = LinkParams(loss=0.5, latency_s=0.2)
    assert seen == [None, deg, deg, CUT, CUT, deg, deg, None]
    assert gates[0].params is None
    assert [(e.type, e.t_s) for e in ev.log] == [("link_degrade", 1.0), ("link_loss", 2.0),
                                                 ("link_restored", 3.0), ("link_restored", 4.0)]
    assert ev.log[0].details == {"duration_s": 3.0, "loss": 0.5, "latency_s": 0.2}


BASE = {"name": "t", "payload": {"mass_kg": 1.0}}


@pytest.mark.parametrize("model, field", [
    ({"loss": 1.0}, "loss"), ({"loss": -0.1}, "loss"), ({"duplicate": 1.0}, "duplicate"),
    ({"reorder": 1.5}, "reorder"), ({"latency_s": -0.01}, "latency_s"), ({"jitter_s": -1}, "jitter_s"),
    ({"bandwidth_bps": 0}, "bandwidth_bps"), ({"burst": {"p_enter": 0.1, "p_exit": 0}}, "p_exit"),
    ({"lossy": 0.1}, "lossy"),
])
def test_link_model_keys_are_validated(model, field):
    with pytest.raises(MissionError) as err:
        parse_mission({**BASE, "robots": {"count": 2, "defaults": {"link_model": model}}})
    msg = str(err.value)
    assert f"link_model.{field}" in msg.replace("burst.", "") or field in msg
    assert "\n" not in msg.strip() and "Traceback" not in msg


def test_link_model_for_all_and_per_robot():
    m = parse_mission({**BASE, "robots": {"defaults": {"link_model": {"loss": 0.1}},
                                          "list": [{}, {"link_model": {"latency_s": 0.3}}, {"link_model": None}]}})
    assert m.robot(1).link_model.params() == LinkParams(loss=0.1)
    assert m.robot(2).link_model.params() == LinkParams(latency_s=0.3)
    assert m.robot(3).link_model is None


def test_both_swarm_builds_put_each_robots_model_on_its_link():
    import socket

    from sim.swarm import SimulatedSwarm
    d = {**BASE, "payload": {"mass_kg": 1.0}, "sensors": {"mode": "geometric"},
         "robots": {"defaults": {"link_model": {"loss": 0.1, "latency_s": 0.05}},
                    "list": [{}, {"link_model": None}]}}
    m = parse_mission(d)
    with SimulatedSwarm.lockstep(m) as sw:
        g = sw.events.gates
        assert [x.params for x in g] == [LinkParams(loss=0.1, latency_s=0.05), None]
        assert sw.companion_transport(0) is g[0] and g[0].clock() == sw.t_s     # simulated time
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    base = 20000 + s.getsockname()[1] % 20000
    s.close()
    with SimulatedSwarm.sitl(m, base_port=base) as sw:
        g = sw.events.gates
        assert all(isinstance(x, ModelledDatagramLink) for x in g)
        assert [x.params for x in g] == [LinkParams(loss=0.1, latency_s=0.05), None]
        assert sw.endpoints[0].links[0].datagrams          # the endpoint still sees datagrams
