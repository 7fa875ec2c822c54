"""A quiescence barrier on real PX4 processes, from outside PX4 (Linux /proc), for lockstep.

PX4 v1.12's lockstep clock waits only for its registered lockstep components; commander,
navigator and the MAVLink threads act whenever the OS runs them. Every PX4 thread that waits for
simulated time or for input blocks (condition variable, semaphore, poll), i.e. is in Linux
state S. `Quiescence.wait()` returns once, for every instance, every thread of the px4 process
and of its child processes (the rcS shell and its px4-<module> clients while PX4 starts) is in
S and no UDP socket the process holds has a receive queue that changed since the last
check: nothing is left that PX4 would do at this simulated time. A datagram sent on loopback is
in the receiver's queue when sendto returns and wakes a poller at once (R), so a pending input
shows as a runnable thread or a fresh queue; a queue that stays full with every thread asleep
has no reader yet (PX4's MAVLink receiver starts after its socket is bound, on PX4's clock). The
threads are read twice, before and after the sockets, with their context-switch counts: quiet
only if none ran between the two reads (`busy`), i.e. all slept at one instant. Threads woken
by a wall-time timeout (a poll timeout) are briefly runnable and go back to sleep; the wait just
sees them later.
"""
from __future__ import annotations

import os
import time

from sim.px4.bridge import Px4LinkError

QUIESCENCE_TIMEOUT_S = 30.0      # wall time a PX4 may stay busy before the wait is an error
_SPIN_SLEEP_S = 100e-6
# PX4 v1.12's MAVLink receivers wake on their own (a wall-clock poll timeout, ~200 times a second);
# inside PX4 nothing wakes them, only a datagram (a fresh queue, state R): their switching between
# the two passes is no sign of work handed on, and counting it failed ~half the checks.
_SELF_WAKING = ("mavlink_rcv",)


def _thread_name(status: bytes) -> str:
    """The `Name:` line of a /proc/<pid>/task/<tid>/status text, read with the state: PX4 names
    some threads from inside them (the MAVLink receiver), after they were first seen."""
    end = status.find(b"\n")
    return status[6:end].strip().decode(errors="replace") if status.startswith(b"Name:") else "?"
_TASK_REFRESH = 250              # waits between re-reads of the threads and sockets (after the boot)

# What the barrier does after PX4's boot (it always runs, PX4 pinned, during the boot):
#   "full": waits after the stacks' writes and every step's answer, PX4 on one CPU;
#   "unpinned": the same waits, PX4 back on every CPU; "pinned": no waits, PX4 stays on one CPU;
#   "free": no waits, PX4 back on every CPU (free-running lockstep after a quiescent boot).
FLIGHT_MODES = ("full", "unpinned", "pinned", "free")


def _state(stat: str) -> str:
    """Field 3 of /proc/.../stat (after the parenthesised command name, which may hold spaces)."""
    return stat[stat.rfind(")") + 2]


def _read(path: str) -> str | None:
    try:
        with open(path) as f:
            return f.read()
    except (FileNotFoundError, ProcessLookupError):
        return None


def _port(addr: str) -> int:
    return int(addr.rsplit(":", 1)[1], 16)


def socket_queues() -> dict[int, tuple[int, str]]:
    """{socket inode: (receive-queue bytes, "udp 14581 <- 14541")} of every UDP socket."""
    out: dict[int, tuple[int, str]] = {}
    for name in ("udp", "udp6"):
        text = _read(f"/proc/net/{name}")
        if not text:
            continue
        for line in text.splitlines()[1:]:
            f = line.split()
            if len(f) > 9:
                out[int(f[9])] = (int(f[4].split(":")[1], 16), f"{name} {_port(f[1])} <- {_port(f[2])}")
    return out


def socket_inodes(pid: int) -> set[int]:
    """Inodes of the sockets process `pid` holds."""
    out: set[int] = set()
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return out
    for fd in fds:
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            out.add(int(link[8:-1]))
    return out


class Quiescence:
    """`Quiescence(pids)`: one px4 process per instance. `busy()` names what is not quiet (None
    when all is), `wait()` spins until all is quiet; counts `waits` and `spins` (checks that
    found something busy). `pin_cpu`: every thread found is put on that one CPU (PX4's lockstep
    modules run in parallel work-queue threads; on two cores their order within one step varied
    and so did the flight; on one it repeated). `children` (the boot: rcS and its clients) adds
    the threads of child processes; the thread list is re-read every check while `children`, else every
    `_TASK_REFRESH` waits. (TCP is not checked: reading /proc/net/tcp costs ~7 ms here; the
    simulator link's reader answers every step, which the bridge waits for.)"""

    def __init__(self, pids: list[int], *, timeout_s: float = QUIESCENCE_TIMEOUT_S, children: bool = True,
                 pin_cpu: int | None = None):
        self.pids = [int(p) for p in pids]
        self.pin_cpu = pin_cpu
        self.timeout_s = float(timeout_s)
        self.children = children
        self._status_fds: dict[tuple[int, int], int] = {}     # (pid, tid) -> fd of /proc/pid/task/tid/status
        self._switches: dict[tuple[int, int], bytes] = {}
        self._inodes: dict[int, set[int]] = {}
        self._queued: dict[int, int] = {}         # inode -> receive queue at the last check
        self.waits = self.spins = self.late_wakes = 0

    def _tasks(self, pid: int) -> list[tuple[int, int]]:
        """(pid, tid) of every thread of pid and (with `children`) of its descendants."""
        out, todo = [], [pid]
        while todo:
            p = todo.pop()
            try:
                tids = os.listdir(f"/proc/{p}/task")
            except (FileNotFoundError, ProcessLookupError):
                continue
            for t in tids:
                out.append((p, int(t)))
                if self.children:
                    kids = _read(f"/proc/{p}/task/{t}/children")
                    if kids:
                        todo += [int(k) for k in kids.split()]
        return out

    def refresh(self) -> None:
        """Read (and pin) the threads now, without waiting."""
        self._refresh()

    def _refresh(self) -> None:
        want = {pt for pid in self.pids for pt in self._tasks(pid)}
        for pt in list(self._status_fds):
            if pt not in want:
                os.close(self._status_fds.pop(pt))
        for p, t in want - self._status_fds.keys():
            if self.pin_cpu is not None:
                try:
                    os.sched_setaffinity(t, {self.pin_cpu})
                except OSError:                 # the thread ended
                    pass
            try:
                self._status_fds[(p, t)] = os.open(f"/proc/{p}/task/{t}/status", os.O_RDONLY)
            except OSError:
                pass
        for pid in self.pids:
            self._inodes[pid] = socket_inodes(pid)

    def _scan(self, before: dict | None) -> str | None:
        """One pass over the threads: the first one not asleep or (with `before`, the previous
        pass's counts) one that ran since that pass; fills `self._switches` with each thread's
        context-switch counts (the tail of /proc/.../status)."""
        switches = self._switches = {}
        for pt, fd in list(self._status_fds.items()):
            try:
                status = os.pread(fd, 4096, 0)
            except OSError:                     # the thread ended
                os.close(self._status_fds.pop(pt))
                continue
            i = status.find(b"State:\t") + 7
            st = status[i:i + 1]
            count = status[status.rfind(b"\nvoluntary_ctxt_switches:"):]
            switches[pt] = count
            if st and st not in b"SZXtTI":
                return f"pid {pt[0]} thread {pt[1]} ({_thread_name(status)}) state {st.decode()}"
            if before is not None and before.get(pt, count) != count \
                    and not _thread_name(status).startswith(_SELF_WAKING):
                return f"pid {pt[0]} thread {pt[1]} ({_thread_name(status)}) ran during the check"
        return None

    def busy(self, strict: bool = True) -> str | None:
        """What is not quiet, or None. `strict`: two passes over the threads around the socket
        check; every thread asleep in both and none switched in or out between them means all
        slept at one instant. One pass alone (`strict=False`) can read a thread asleep that runs
        a moment later: woken by a thread read after it, or by its own wall-clock timer (PX4
        v1.12's `simulator start` polls every 100 us of wall time for the first HIL_SENSOR, then
        rcS goes on). `late_wakes` counts the checks the second pass turned busy."""
        what = self._scan(None)
        if what is not None:
            return what
        first = self._switches
        queues = None
        for pid in self.pids:
            queues = socket_queues() if queues is None else queues
            for ino in self._inodes.get(pid, ()):
                q = queues.get(ino)
                if q is not None and q[0] and self._queued.get(ino) != q[0]:
                    self._queued[ino] = q[0]
                    return f"pid {pid} socket {q[1]}: {q[0]} bytes unread"
                self._queued[ino] = 0 if q is None else q[0]
        if not strict:
            return None
        what = self._scan(first)
        if what is not None:
            self.late_wakes += 1
        return what

    def _check(self, strict: bool = True) -> str | None:
        """`busy()`; with `children` the thread list is read before and after it (rcS forks a
        client per command: a fork between the list and the states would go unseen)."""
        if not self.children:
            return self.busy(strict)
        self._refresh()
        before = set(self._status_fds)
        what = self.busy(strict)
        if what is None:
            self._refresh()
            if set(self._status_fds) != before:
                what = "the process tree changed"
        return what

    def wait(self, strict: bool = True) -> None:
        """Until `busy(strict)` is None; Px4LinkError (what stayed busy) after `timeout_s` of wall
        time. `strict=False` only where a thread polls on wall time for an input that is not there
        yet (before PX4's clock starts): the strict check would never pass."""
        if not self.children and self.waits % _TASK_REFRESH == 0:
            self._refresh()
        self.waits += 1
        what = self._check(strict)
        if what is None:
            return
        end = time.monotonic() + self.timeout_s
        while what is not None:
            self.spins += 1
            if time.monotonic() > end:
                raise Px4LinkError(f"PX4 not quiescent after {self.timeout_s:.0f} s: {what}")
            time.sleep(_SPIN_SLEEP_S)
            what = self._check(strict)

    def unpin(self, cpus: set[int]) -> None:
        """Put every PX4 thread back on `cpus`; threads found later are not pinned."""
        self.pin_cpu = None
        for p, t in {pt for pid in self.pids for pt in self._tasks(pid)}:
            try:
                os.sched_setaffinity(t, cpus)
            except OSError:                     # the thread ended
                pass

    def close(self) -> None:
        for fd in self._status_fds.values():
            os.close(fd)
        self._status_fds.clear()
