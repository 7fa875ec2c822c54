"""The flight stacks of one lockstep flight, in this process or spread over worker processes.

`LocalStacks` is the in-process path (`fly(..., workers=1)`): every stack on its own end of the
swarm's byte pipe, stepped in robot order. `WorkerStacks` (`workers=N > 1`) splits the robots
into N contiguous groups: group 0 stays in this process, groups 1..N-1 each run in a forked
worker process. A worker's stacks sit on `_Tap` transports; each tick this process reads every
remote robot's pipe (`transport.read()`, what the stack itself would read at this tick's clock),
sends the bytes and that robot's SensorFrame to its worker, steps its own group, then waits for
every worker (the tick barrier) and writes each remote stack's writes into its pipe, chunk by
chunk and in the order the stack wrote them, before the physics runs. The bytes on every pipe,
the clock they cross it at and each stack's inputs are those of the in-process path, so a flight
is bit-identical for any N (tests/test_workers.py). Events (`tell`) and the recorder's status
reads go to the owning worker and back.

Workers are forked (Linux): the mission and the agent factory are inherited, not pickled.
`usable_cores()` counts the cores this process may run on (os.sched_getaffinity), not assumed.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import traceback
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from flightstack.phases import AgentStatus, Phase
from protocol.messages import SensorFrame
from protocol.transport import ByteTransport


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity; os.cpu_count() where that is unknown)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def resolve_workers(workers: int | str, n_robots: int) -> int:
    """The number of stack groups: an int >= 1, or "auto" (one per usable core), at most one per robot."""
    if workers == "auto":
        w = usable_cores()
    elif isinstance(workers, (int, np.integer)) and not isinstance(workers, bool) and workers >= 1:
        w = int(workers)
    else:
        raise ValueError(f"workers must be an integer >= 1 or 'auto', got {workers!r}")
    return max(1, min(w, n_robots))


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

    @classmethod
    def of(cls, st: AgentStatus) -> "StackTelemetry":
        return cls(st.position_ref_m, st.virtual_node_m, st.payload_ref_m, st.phase, st.neighbours_seen)


class LocalStacks:
    """Every stack in this process, stepped in robot order (today's path)."""

    def __init__(self, stacks: list):
        self.stacks = stacks          # the caller's list (it may still be filling it)

    def sense(self, frames: Optional[Sequence[SensorFrame]]) -> None:
        if frames is not None:
            for ag, frame in zip(self.stacks, frames):
                ag.on_sensors(frame)

    def step(self, t_s: float, want_status: bool = False) -> None:
        for ag in self.stacks:
            ag.step(t_s)

    def on_event(self, robot: int, event) -> bool:
        return bool(self.stacks[robot - 1].on_event(event))

    def telemetry(self) -> list:
        """Per robot an object with agent_telemetry's status fields (valid after a step)."""
        return [ag.status for ag in self.stacks]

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


def _worker_main(conn, mission, robots: list[int], make_agent: Callable) -> None:
    """A worker process: builds its robots' stacks, then serves the parent's messages until "close"."""
    taps = {k: _Tap() for k in robots}
    agents: dict = {}
    try:
        for k in robots:
            agents[k] = make_agent(mission, k, taps[k])
        conn.send(("ok", {k: taps[k].take() for k in robots}))
    except BaseException as err:
        conn.send(("error", _portable(err)))
        return
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        kind = msg[0]
        try:
            if kind == "step":
                _, t_s, inbox, frames, want_status = msg
                for k in robots:
                    taps[k].inbox += inbox[k]
                    if frames is not None:
                        agents[k].on_sensors(frames[k])
                    agents[k].step(t_s)
                tel = {k: StackTelemetry.of(agents[k].status) for k in robots} if want_status else None
                conn.send(("ok", ({k: taps[k].take() for k in robots}, tel)))
            elif kind == "event":
                conn.send(("ok", bool(agents[msg[1]].on_event(msg[2]))))
            elif kind == "status":
                conn.send(("ok", {k: agents[k].status for k in robots}))
            elif kind == "close":
                for k in robots:
                    agents[k].close()
                conn.send(("ok", {k: taps[k].take() for k in robots}))
                return
        except BaseException as err:
            conn.send(("error", _portable(err)))


def _portable(err: BaseException) -> BaseException:
    """The exception itself when it pickles (the parent reports it as in-process), else a
    RuntimeError with its text."""
    import pickle
    try:
        pickle.dumps(err)
        return err
    except Exception:
        return RuntimeError(f"{type(err).__name__}: {err}\n{traceback.format_exc()}")


class WorkerStacks:
    """Group 0 in this process, groups 1.. in forked worker processes (module docstring)."""

    def __init__(self, mission, make_agent: Callable, transports: Sequence[ByteTransport], groups: int):
        self.n = len(transports)
        self.transports = list(transports)
        self.groups = robot_groups(self.n, groups)
        self.owner = {k: g for g, rs in enumerate(self.groups) for k in rs}
        self.local: dict = {}
        self.procs, self.conns = [], []
        self._status: dict[int, object] = {}
        ctx = mp.get_context("fork")
        try:
            for rs in self.groups[1:]:          # fork before building anything of our own
                parent, child = ctx.Pipe()
                p = ctx.Process(target=_worker_main, args=(child, mission, rs, make_agent), daemon=True)
                p.start()
                child.close()
                self.procs.append(p)
                self.conns.append(parent)
            for k in self.groups[0]:
                self.local[k] = make_agent(mission, k, self.transports[k - 1])
            for w, conn in enumerate(self.conns):
                self._write(self._recv(w))
        except BaseException:
            self._stop()
            raise
        self._frames: Optional[Sequence[SensorFrame]] = None

    # -- the tick ------------------------------------------------------------------------
    def sense(self, frames: Optional[Sequence[SensorFrame]]) -> None:
        self._frames = frames

    def step(self, t_s: float, want_status: bool = False) -> None:
        frames, self._frames = self._frames, None
        for w, conn in enumerate(self.conns):
            rs = self.groups[w + 1]
            inbox = {k: self.transports[k - 1].read() for k in rs}
            fr = None if frames is None else {k: frames[k - 1] for k in rs}
            conn.send(("step", t_s, inbox, fr, want_status))
        err = None
        try:
            for k, ag in self.local.items():
                if frames is not None:
                    ag.on_sensors(frames[k - 1])
                ag.step(t_s)
        except BaseException as e:              # still collect every worker's answer
            err = e
        for w in range(len(self.conns)):        # the tick barrier: every worker answers
            try:
                writes, tel = self._recv(w)
            except BaseException as e:          # keep draining the others first
                err = err or e
                continue
            self._write(writes)
            if tel is not None:
                self._status.update(tel)
        if err is not None:
            raise err

    def on_event(self, robot: int, event) -> bool:
        g = self.owner[robot]
        if g == 0:
            return bool(self.local[robot].on_event(event))
        self.conns[g - 1].send(("event", robot, event))
        return bool(self._recv(g - 1))

    def telemetry(self) -> list:
        """Per robot its status fields as of the last step with want_status (local ones: now)."""
        out = []
        for k in range(1, self.n + 1):
            out.append(self.local[k].status if k in self.local else self._status.get(k) or _EMPTY)
        return out

    def statuses(self) -> list[AgentStatus]:
        st = {k: ag.status for k, ag in self.local.items()}
        for w, conn in enumerate(self.conns):
            conn.send(("status",))
            st.update(self._recv(w))
        return [st[k] for k in range(1, self.n + 1)]

    def close(self) -> None:
        try:
            for k, ag in self.local.items():
                ag.close()
            for w, conn in enumerate(self.conns):
                conn.send(("close",))
                self._write(self._recv(w))
            for k in range(1, self.n + 1):
                if k not in self.local:
                    self.transports[k - 1].close()
        finally:
            self._stop()

    # -- helpers -------------------------------------------------------------------------
    def _recv(self, w: int):
        try:
            status, payload = self.conns[w].recv()
        except EOFError:
            raise RuntimeError(f"stack worker {w + 1} (robots {self.groups[w + 1][0]}-{self.groups[w + 1][-1]}) "
                               f"exited") from None
        if status == "error":
            raise payload
        return payload

    def _write(self, writes: dict[int, list[bytes]]) -> None:
        for k, chunks in writes.items():
            tr = self.transports[k - 1]
            for c in chunks:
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
