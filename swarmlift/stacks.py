"""The flight stacks of one lockstep flight, in this process or in worker processes.

`LocalStacks` is the in-process path (`fly(..., workers=1)`): every stack on its own end of the
swarm's byte pipe, stepped in robot order. `WorkerStacks` (`workers=N > 1`): N - 1 forked worker
processes, each running a contiguous group of robots' stacks on `_Tap` transports; this process
keeps the world and the vehicle side. Per tick, `start(t)` reads every robot's pipe (what its
stack would read itself at this tick's clock) and sends each worker one message: its robots'
bytes and SensorFrames (`pack_frames`: the arrays stacked by kind, so a message pickles three
arrays instead of three or four per robot); the workers step while this process runs the
physics and answer with one list of writes per robot and, on sampled ticks, their group's
status already batched for the recorder (`status_telemetry`); `finish()` (the tick
barrier) waits for every worker and writes each stack's writes into its pipe, chunk by chunk in
the order the stack wrote them, stamped with the clock of the tick they were made in
(`ModelledLink.write_at`). The autopilots read those bytes only at the next tick's endpoint
update, so every pipe carries the same bytes at the same clock and every stack gets the same
inputs as in-process: a flight is bit-identical for any N (tests/test_workers.py). With a
portable sensor suite (`SimulatedSwarm.sense_elsewhere`) the workers sample the frames too:
`sense_ahead(inputs)` sends the next tick's inputs (`pack_inputs`) right after the physics, every
worker samples every robot's frames (the suite forked along: the same random state in each)
while this process runs the next tick's events and endpoints, and `start` tells it whether they
stood (`same_inputs`) or sends the tick's own, on which the sample is undone and taken again. Ticks the
recorder samples (it reads the stacks' status) and events (`tell`, answered by the owning worker)
are collected before the physics. Pipes that cannot take a clock (test stand-ins) are collected
before the physics every tick. One difference: a stack that crashes is reported after that
tick's physics (its error's time one tick later than in-process).

Signals: a message on a worker pipe is read or written whole or not at all. Ctrl-C / SIGTERM
(which `swarmlift fly` makes a KeyboardInterrupt) while this process waits for a worker interrupts
the wait; one that lands while a message is half read or written is held (`_SignalGuard`) until
the message is whole and booked, then raised. A reply abandoned by an interrupted request is
skipped when the next one is read, so the pipes never fall out of step (an error in it is raised
once that next reply is read); `close()` stops every
worker (closed pipe, join, kill after 5 s) even when interrupted again.

Workers are forked (Linux): the mission and the agent factory are inherited, not pickled.
`usable_cores()` counts the cores this process may run on (os.sched_getaffinity), not assumed.
"""
from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import os
import pickle
import signal
import threading
import traceback
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from flightstack.phases import AgentStatus, Phase
from protocol.link_model import ModelledLink
from protocol.messages import LidarScan, PayloadDetection, SensorFrame, TensionReading
from protocol.transport import ByteTransport
from sim.autopilot.api import SwarmEstimates
from sim.sensors.suite import SensorSuite, same_inputs
from sim.state import WorldState
from sim.swarm import SenseInputs, SenseRequest, mask_dropouts, sensor_frames


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity; os.cpu_count() where that is unknown)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def resolve_workers(workers: int | str, n_robots: int) -> int:
    """Processes of one flight: an int >= 1, or "auto" (one per usable core); 1 = everything in
    this process, N > 1 = this one (world and vehicle side) + N - 1 stack workers, at most one per robot."""
    if workers == "auto":
        w = usable_cores()
    elif isinstance(workers, (int, np.integer)) and not isinstance(workers, bool) and workers >= 1:
        w = int(workers)
    else:
        raise ValueError(f"workers must be an integer >= 1 or 'auto', got {workers!r}")
    return max(1, min(w, n_robots + 1))


def robot_groups(n_robots: int, groups: int) -> list[list[int]]:
    """Robots 1..n in `groups` contiguous blocks of near-equal size (the first ones one larger)."""
    base, extra = divmod(n_robots, groups)
    out, k = [], 1
    for g in range(groups):
        size = base + (1 if g < extra else 0)
        out.append(list(range(k, k + size)))
        k += size
    return out


@dataclass(frozen=True)
class StackTelemetry:
    """What the recorder reads of one stack's status (agent_telemetry's fields)."""
    position_ref_m: Optional[np.ndarray]
    virtual_node_m: Optional[np.ndarray]
    payload_ref_m: Optional[np.ndarray]
    phase: Phase
    neighbours_seen: int


class LocalStacks:
    """Every stack in this process, stepped in robot order (today's path)."""

    def __init__(self, stacks: list):
        self.stacks = stacks          # the caller's list (it may still be filling it)

    def sense(self, frames: Optional[Sequence[SensorFrame]], request: Optional[SenseRequest] = None) -> None:
        if request is not None:
            raise ValueError("in-process stacks take the swarm's frames: it samples them itself")
        if frames is not None:
            for ag, frame in zip(self.stacks, frames):
                ag.on_sensors(frame)

    def sense_ahead(self, inputs: Optional[SenseInputs]) -> None:
        pass

    overlaps = False

    def step(self, t_s: float, want_status: bool = False) -> None:
        for ag in self.stacks:
            ag.step(t_s)

    start = step

    def finish(self) -> None:
        pass

    def on_event(self, robot: int, event) -> bool:
        return bool(self.stacks[robot - 1].on_event(event))

    def robot_telemetry(self):
        """Every stack's status fields batched (swarmlift.fly.status_telemetry; valid after a step)."""
        from swarmlift.fly import status_telemetry
        return status_telemetry([ag.status for ag in self.stacks])

    def statuses(self) -> list[AgentStatus]:
        return [ag.status for ag in self.stacks]

    def close(self) -> None:
        for ag in self.stacks:
            ag.close()


class _Tap:
    """A worker's end of one robot's pipe: reads what the parent handed over this tick, keeps
    every write (one chunk per write call) for the parent to put on the real pipe."""

    def __init__(self):
        self.inbox = b""
        self.out: list[bytes] = []
        self.closed = False

    def read(self, max_bytes: Optional[int] = None) -> bytes:
        if max_bytes is None or max_bytes >= len(self.inbox):
            data, self.inbox = self.inbox, b""
        else:
            data, self.inbox = self.inbox[:max_bytes], self.inbox[max_bytes:]
        return data

    def write(self, data: bytes) -> None:
        if not self.closed and data:
            self.out.append(bytes(data))

    def take(self) -> list[bytes]:
        out, self.out = self.out, []
        return out

    def close(self) -> None:
        self.closed = True


def _plain_rows(a, ndim: int) -> bool:
    """A float64 array of this rank with 3 columns, C-contiguous: its pickled copy would be a
    C-ordered float64 array, and so is a row view of one stacked copy (same values, same numba
    type). Anything else (another dtype, Fortran order, a strided view) takes the pickled path."""
    return (type(a) is np.ndarray and a.dtype == np.float64 and a.ndim == ndim and a.shape[-1] == 3
            and a.flags.c_contiguous and a.flags.aligned)


def pack_frames(frames: Sequence[SensorFrame]) -> tuple:
    """A worker's robots' SensorFrames for the pipe: the scalars in one tuple per robot, the arrays
    stacked by kind (LiDAR points, camera bearings, cable directions: three arrays in all instead of
    three or four per robot). `unpack_frames` rebuilds frames equal field by field (the same Python
    scalars; every array a C-ordered float64 view of its row(s) of a fresh stacked copy, as a
    pickled array is a fresh C-ordered copy). Frames of any other shape go pickled as they are."""
    rows, pts, bear, cdir = [], [], [], []
    for fr in frames:
        if type(fr) is not SensorFrame:
            return ("frames", list(frames))
        li, pa, te = fr.lidar, fr.payload, fr.tension
        lrow = prow = trow = None
        if li is not None:
            if type(li) is not LidarScan or not _plain_rows(li.points_m, 2):
                return ("frames", list(frames))
            pts.append(li.points_m)
            lrow = (li.t_s, len(li.points_m), li.range_m)
        if pa is not None:
            if type(pa) is not PayloadDetection or not _plain_rows(pa.bearing_unit, 1):
                return ("frames", list(frames))
            bear.append(pa.bearing_unit)
            prow = (pa.t_s, pa.detected, pa.distance_m)
        if te is not None:
            if type(te) is not TensionReading or not _plain_rows(te.direction_unit, 1):
                return ("frames", list(frames))
            cdir.append(te.direction_unit)
            trow = (te.t_s, te.tension_n, te.attached)
        rows.append((fr.t_s, lrow, prow, trow))
    return ("packed", rows, np.concatenate(pts) if pts else None, np.array(bear) if bear else None,
            np.array(cdir) if cdir else None)


def unpack_frames(packed: tuple) -> list[SensorFrame]:
    """The frames `pack_frames` packed, in order."""
    if packed[0] == "frames":
        return packed[1]
    _, rows, pts, bear, cdir = packed
    out, ip, ib, ic = [], 0, 0, 0
    for t_s, lrow, prow, trow in rows:
        li = pa = te = None
        if lrow is not None:
            lt, k, rng = lrow
            li = LidarScan(lt, pts[ip:ip + k], rng)
            ip += k
        if prow is not None:
            pa = PayloadDetection(prow[0], prow[1], bear[ib], prow[2])
            ib += 1
        if trow is not None:
            te = TensionReading(trow[0], trow[1], cdir[ic], trow[2])
            ic += 1
        out.append(SensorFrame(t_s, li, pa, te))
    return out


_STATE_FIELDS = tuple(f.name for f in dataclasses.fields(WorldState))


_F64, _BOOL = np.dtype(np.float64), np.dtype(np.bool_)


def _pack_values(values: Sequence) -> tuple:
    """The float64 arrays among `values` as one byte string, the bool arrays as another (each
    array's elements in C order), their shapes, and the rest (scalars, None) as they are: byte
    strings pickle as one copy, where every ndarray costs its reducer (a 6-robot tick's inputs:
    ~20 -> ~12 us to pack and pickle, /tmp script)."""
    f64, b1, spec = [], [], []
    for v in values:
        if type(v) is np.ndarray:
            dt = v.dtype
            if dt == _F64:
                f64.append(v)
                spec.append((0, v.shape))
                continue
            if dt == _BOOL:
                b1.append(v)
                spec.append((1, v.shape))
                continue
        spec.append((2, v))
    return (b"".join([a.tobytes() for a in f64]), b"".join([a.tobytes() for a in b1]), spec)


def _unpack_values(packed: tuple) -> list:
    """`_pack_values`' values: every array a C-ordered, writeable view of its part of a fresh
    buffer of its dtype (the same values, dtype and shape)."""
    fbytes, bbytes, spec = packed
    bufs = (np.frombuffer(fbytes, dtype=np.float64).copy(), np.frombuffer(bbytes, dtype=np.bool_).copy())
    out, at = [], [0, 0]
    for kind, v in spec:
        if kind == 2:
            out.append(v)
        else:
            size, k = math.prod(v), at[kind]
            out.append(bufs[kind][k:k + size].reshape(v))
            at[kind] = k + size
    return out


def pack_inputs(inputs: SenseInputs) -> tuple:
    """A tick's sample inputs for the pipe (`unpack_inputs`): the truth's and the estimates'
    float arrays in one buffer."""
    st, est = inputs.truth, inputs.estimates
    values = [getattr(st, name) for name in _STATE_FIELDS]
    return (_pack_values(values if est is None else values + list(est)), est is not None)


def unpack_inputs(packed: tuple) -> SenseInputs:
    """The SenseInputs `pack_inputs` packed: equal field by field."""
    values = _unpack_values(packed[0])
    k = len(_STATE_FIELDS)
    return SenseInputs(WorldState(**dict(zip(_STATE_FIELDS, values[:k]))),
                       SwarmEstimates(*values[k:]) if packed[1] else None)


def _worker_main(conn, mission, robots: list[int], make_agent: Callable, inherited: tuple = (),
                 suite: Optional[SensorSuite] = None) -> None:
    """A worker process: builds its robots' stacks, then serves the parent's messages until "close".
    Ctrl-C, SIGTERM and SIGHUP (sent to the whole process group) are the parent's to handle: it
    ends the flight, still collects the stacks' statuses and closes the workers; a worker whose
    parent is gone sees its pipe close and exits. `inherited`: the parent's ends of this worker's
    pipe and of the earlier workers' ones, forked along and closed here at once (held open,
    they would keep the workers from ever seeing the parent close or die). `suite`: the swarm's
    sensor suite when the frames are sampled here (`SimulatedSwarm.sense_elsewhere`; forked along,
    its random stream continues here): every worker samples every robot's frames (the same draws
    from the same state) and keeps its group's."""
    from swarmlift.fly import status_telemetry
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    for c in inherited:
        c.close()
    taps = {k: _Tap() for k in robots}
    agents: dict = {}
    lo, hi = robots[0] - 1, robots[-1]
    ahead = None            # (suite checkpoint, frames, error) of a sample taken ahead ("ahead")
    try:
        for k in robots:
            agents[k] = make_agent(mission, k, taps[k])
        _put(conn, ("ok", [taps[k].take() for k in robots]))
    except BaseException as err:
        _put(conn, ("error", _portable(err)))
        return
    while True:
        try:
            msg = _take(conn)
        except EOFError:
            return
        kind = msg[0]
        if kind == "ahead":                     # no reply: sampled while the parent runs events and endpoints
            cp = suite.checkpoint()
            try:
                ahead = (cp, sensor_frames(suite, unpack_inputs(msg[1])), None)
            except BaseException as err:
                ahead = (cp, None, err)
            continue
        try:
            if kind == "step":
                _, t_s, inbox, packed, want_status, sense = msg
                taken, ahead = ahead, None
                if sense is not None and sense[0] == "ahead":     # the inputs stood: the sample taken ahead
                    if taken[2] is not None:
                        raise taken[2]
                    frames = mask_dropouts(taken[1][lo:hi], sense[1][lo:hi])
                else:
                    if taken is not None:       # taken on inputs that did not stand: undone
                        suite.restore(taken[0])
                    if sense is not None:
                        frames = mask_dropouts(sensor_frames(suite, unpack_inputs(sense[1]))[lo:hi], sense[2][lo:hi])
                    else:
                        frames = None if packed is None else unpack_frames(packed)
                for i, k in enumerate(robots):
                    taps[k].inbox += inbox[i]
                    if frames is not None:
                        agents[k].on_sensors(frames[i])
                    agents[k].step(t_s)
                tel = status_telemetry([agents[k].status for k in robots]) if want_status else None
                _put(conn, ("ok", ([taps[k].take() for k in robots], tel)))
            elif kind == "event":
                _put(conn, ("ok", bool(agents[msg[1]].on_event(msg[2]))))
            elif kind == "status":
                _put(conn, ("ok", {k: agents[k].status for k in robots}))
            elif kind == "close":
                for k in robots:
                    agents[k].close()
                _put(conn, ("ok", [taps[k].take() for k in robots]))
                return
        except BaseException as err:
            try:
                _put(conn, ("error", _portable(err)))
            except OSError:                     # the parent is gone: nothing to report to
                return


def _put(conn, msg) -> None:
    """One message on a worker pipe: pickled here at the highest protocol and sent as one byte
    string (Connection.send's ForkingPickler copies its reducer table per call and pickles arrays
    at protocol 4: ~40 % slower on a tick's message; nothing sent here needs its reducers)."""
    conn.send_bytes(pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL))


def _take(conn):
    """The next message `_put` sent, whole."""
    return pickle.loads(conn.recv_bytes())


def _portable(err: BaseException) -> BaseException:
    """The exception itself when it pickles (the parent reports it as in-process), else a
    RuntimeError with its text."""
    try:
        pickle.dumps(err)
        return err
    except Exception:
        return RuntimeError(f"{type(err).__name__}: {err}\n{traceback.format_exc()}")


class _SignalGuard:
    """Holds SIGINT / SIGTERM / SIGHUP while a pipe message is half read or written: inside
    `with guard:` a signal is noted, and on leaving the handler this process had runs (for
    Ctrl-C: KeyboardInterrupt). Outside, the handlers are this process's own, so waits stay
    interruptible. Signals with the default action or ignored are left alone, as is a guard made
    outside the main thread (Python runs signal handlers there only)."""

    SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))

    def __init__(self):
        self.held: list[tuple[int, object]] = []
        self.depth = 0
        self.saved: dict[int, Callable] = {}
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in self.SIGNALS:
            h = signal.getsignal(sig)
            if callable(h):
                self.saved[sig] = h
                signal.signal(sig, self._note)

    def _note(self, signum, frame) -> None:
        if self.depth:
            self.held.append((signum, frame))
        else:
            self.saved.get(signum, signal.default_int_handler)(signum, frame)

    def __enter__(self) -> "_SignalGuard":
        self.depth += 1
        return self

    def __exit__(self, *exc) -> None:
        self.depth -= 1
        if not self.depth and self.held:
            (signum, frame), self.held = self.held[0], []
            self.saved.get(signum, signal.default_int_handler)(signum, frame)

    def restore(self) -> None:
        """This process's own handlers back (where nobody replaced the guard's since)."""
        for sig, h in self.saved.items():
            if signal.getsignal(sig) == self._note:
                signal.signal(sig, h)


class WorkerStacks:
    """Every stack in forked worker processes, one contiguous group of robots each (module docstring)."""

    def __init__(self, mission, make_agent: Callable, transports: Sequence[ByteTransport], processes: int,
                 sensors: Optional[SensorSuite] = None):
        self.n = len(transports)
        self.transports = list(transports)
        self.groups = robot_groups(self.n, processes)
        self.owner = {k: g for g, rs in enumerate(self.groups) for k in rs}
        # handing the writes over after the physics needs a pipe that takes the tick's clock
        self.overlaps = all(isinstance(tr, ModelledLink) for tr in self.transports)
        self.procs, self.conns = [], []
        self._owed: list[int] = []                  # per worker: replies to asks not yet read
        self._skipped: list[Optional[BaseException]] = []   # per worker: an error in a skipped reply, to raise
        self._guard = _SignalGuard()
        from swarmlift.fly import status_telemetry
        self._tel = [status_telemetry([_EMPTY] * len(rs)) for rs in self.groups]   # per worker, before any status
        self._frames: Optional[Sequence[SensorFrame]] = None
        self._request: Optional[SenseRequest] = None
        self._ahead: Optional[SenseInputs] = None       # inputs sent ahead for the next tick's frames
        self.sensors = sensors
        self._pending_t: Optional[float] = None     # a step sent and not yet collected
        self._awaiting: list[int] = []              # ... by these workers
        ctx = mp.get_context("fork")
        try:
            for rs in self.groups:
                parent, child = ctx.Pipe()
                p = ctx.Process(target=_worker_main, args=(child, mission, rs, make_agent, (*self.conns, parent),
                                                           sensors), daemon=True)
                p.start()
                child.close()
                self.procs.append(p)
                self.conns.append(parent)
                self._owed.append(1)            # its "ok" once its stacks are built
                self._skipped.append(None)
            for w in range(len(self.conns)):
                self._write(w, self._reply(w), None)
        except BaseException:
            try:
                with self._guard:
                    self._stop()
            finally:
                self._guard.restore()
            raise

    # -- the tick ------------------------------------------------------------------------
    def sense(self, frames: Optional[Sequence[SensorFrame]], request: Optional[SenseRequest] = None) -> None:
        """This tick's frames (sampled here) or, with the sensors in the workers, its request."""
        if request is not None and self.sensors is None:
            raise ValueError("a sense request needs the swarm's sensor suite in the workers (sensors=)")
        self._frames, self._request = frames, request

    def sense_ahead(self, inputs: Optional[SenseInputs]) -> None:
        """The next tick's sample inputs as they stand after the physics: every worker samples its
        frames while this process runs the next tick's events and endpoints; `start` then says
        whether they stood (`same_inputs`) or sends the inputs that count."""
        if inputs is None:
            return
        msg = ("ahead", pack_inputs(inputs))
        for w in range(len(self.conns)):
            with self._guard:
                self._send(w, msg)
        self._ahead = inputs

    def step(self, t_s: float, want_status: bool = False) -> None:
        self.start(t_s, want_status)
        self.finish()

    def start(self, t_s: float, want_status: bool = False) -> None:
        """Hand every worker its robots' bytes (read now, at this tick's clock) and frames."""
        frames, self._frames = self._frames, None
        request, self._request = self._request, None
        ahead, self._ahead = self._ahead, None
        sense = None
        if request is not None:
            off = request.perception_off
            stood = ahead is not None and same_inputs(ahead.truth, ahead.estimates, request.inputs.truth,
                                                      request.inputs.estimates)
            sense = ("ahead", off) if stood else ("inputs", pack_inputs(request.inputs), off)
        for w in range(len(self.conns)):
            rs = self.groups[w]
            with self._guard:                   # the bytes read are handed over, and awaited
                inbox = [self.transports[k - 1].read() for k in rs]
                fr = None if frames is None else pack_frames(frames[rs[0] - 1:rs[-1]])
                self._send(w, ("step", t_s, inbox, fr, want_status, sense))
                self._awaiting.append(w)
        self._pending_t = t_s

    def finish(self) -> None:
        """The tick barrier: every worker's answer; their writes go on the pipes at the clock of
        the tick they were made in. No-op when nothing is pending."""
        t_s, err = self._pending_t, None
        while self._awaiting:                   # a Ctrl-C here leaves the rest for the next call
            w = self._awaiting[0]
            self._skip_owed(w)
            self._wait(w)
            with self._guard:                   # a reply read is a reply booked
                skipped, self._skipped[w] = self._skipped[w], None   # an interrupted ask's error came first
                err = err or skipped
                try:
                    writes, tel = self._recv(w)
                except Exception as e:          # keep draining the others first
                    self._awaiting.pop(0)
                    err = err or e
                    continue
                self._awaiting.pop(0)
                self._write(w, writes, t_s)
                if tel is not None:
                    self._tel[w] = tel
        self._pending_t = None
        if err is not None:
            raise err

    def on_event(self, robot: int, event) -> bool:
        self.finish()
        return bool(self._ask(self.owner[robot], ("event", robot, event)))

    def robot_telemetry(self):
        """Every stack's status fields batched, as of the last step with want_status (each
        worker batches its group's: swarmlift.fly.status_telemetry)."""
        from swarmlift.report.recorder import RobotTelemetry
        tels = self._tel
        if len(tels) == 1:
            return tels[0]
        return RobotTelemetry(np.concatenate([t.ref_m for t in tels]), np.concatenate([t.node_m for t in tels]),
                              np.concatenate([t.payload_ref_m for t in tels]), [m for t in tels for m in t.mode],
                              np.concatenate([t.neighbours_seen for t in tels]))

    def statuses(self) -> list[AgentStatus]:
        self.finish()
        st: dict[int, AgentStatus] = {}
        for w in range(len(self.conns)):
            st.update(self._ask(w, ("status",)))
        return [st[k] for k in range(1, self.n + 1)]

    def close(self) -> None:
        try:
            try:
                self.finish()
            except Exception:
                pass
            for w in range(len(self.conns)):
                self._write(w, self._ask(w, ("close",)), None)
            for tr in self.transports:
                tr.close()
        finally:
            try:
                with self._guard:               # a second Ctrl-C still stops every worker
                    self._stop()
            finally:                            # ... and a Ctrl-C held during it leaves no handler behind
                self._guard.restore()

    # -- helpers -------------------------------------------------------------------------
    def _ask(self, w: int, msg: tuple):
        """Send `msg` to worker w and return its reply. Interrupted before the reply is read, that
        reply stays owed and the next read skips it (replies come in request order)."""
        with self._guard:
            self._send(w, msg)
            self._owed[w] += 1
        return self._reply(w)

    def _reply(self, w: int):
        """The reply to the newest ask of worker w, older owed ones skipped; an error among those
        is raised once this reply is read (the pipe stays in step)."""
        self._skip_owed(w, keep=1)
        self._wait(w)
        with self._guard:
            self._owed[w] -= 1
            status, payload = self._recv_one(w)
        skipped, self._skipped[w] = self._skipped[w], None
        if skipped is not None:
            raise skipped
        if status == "error":
            raise payload
        return payload

    def _skip_owed(self, w: int, keep: int = 0) -> None:
        """Read and drop worker w's owed replies but the last `keep`; the first error among them (a
        stack that failed on an ask whose caller was interrupted) is kept in `_skipped[w]` for the
        next reply read to raise."""
        while self._owed[w] > keep:
            self._wait(w)
            with self._guard:
                self._owed[w] -= 1
                status, payload = self._recv_one(w)
                if status == "error" and self._skipped[w] is None:
                    self._skipped[w] = payload

    def _send(self, w: int, msg: tuple) -> None:
        try:
            _put(self.conns[w], msg)
        except (BrokenPipeError, ConnectionResetError):
            rs = self.groups[w]
            raise RuntimeError(f"stack worker {w + 1} (robots {rs[0]}-{rs[-1]}) exited") from None

    def _wait(self, w: int) -> None:
        """Until worker w's next message (or its end) is there: interruptible, nothing read yet."""
        self.conns[w].poll(None)

    def _recv(self, w: int):
        status, payload = self._recv_one(w)
        if status == "error":
            raise payload
        return payload

    def _recv_one(self, w: int) -> tuple:
        """Worker w's next message whole (status, payload); call it inside the guard."""
        try:
            return _take(self.conns[w])
        except (EOFError, OSError):
            rs = self.groups[w]
            raise RuntimeError(f"stack worker {w + 1} (robots {rs[0]}-{rs[-1]}) exited") from None

    def _write(self, w: int, writes: list[list[bytes]], t_s: Optional[float]) -> None:
        """Worker w's robots' writes (one list of chunks per robot, in group order) on their pipes."""
        for k, chunks in zip(self.groups[w], writes):
            tr = self.transports[k - 1]
            for c in chunks:
                if t_s is not None and self.overlaps:
                    tr.write_at(t_s, c)
                else:
                    tr.write(c)

    def _stop(self) -> None:
        for conn in self.conns:
            conn.close()
        for p in self.procs:
            p.join(timeout=5.0)
            if p.is_alive():
                p.kill()
                p.join()
        self.conns, self.procs = [], []


_EMPTY = StackTelemetry(None, None, None, Phase.INIT, 0)
