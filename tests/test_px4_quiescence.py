"""The quiescence barrier (sim/px4/quiescence.py) on stand-in processes, no PX4 needed: a busy
thread, a busy child process and a freshly filled UDP queue keep it waiting; sleepers and a queue
nobody reads (unchanged between checks) do not; a process that never settles is a one-line error."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from sim.px4.bridge import Px4LinkError
from sim.px4.quiescence import Quiescence

_SLEEPER = "import time\nwhile True: time.sleep(1)"


def _proc(code: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code])


def _until_asleep(q: Quiescence, limit_s: float = 5.0) -> None:
    end = time.monotonic() + limit_s
    while q.busy() is not None:
        assert time.monotonic() < end, q.busy()
        time.sleep(0.01)


def test_sleeping_process_is_quiet_a_spinning_one_is_not():
    sleeper, spinner = _proc(_SLEEPER), _proc("while True: pass")
    try:
        q = Quiescence([sleeper.pid], timeout_s=2.0)
        q._refresh()
        _until_asleep(q)
        q.wait()
        assert q.spins == 0 and q.waits == 1
        busy = Quiescence([spinner.pid], timeout_s=0.3)
        t0 = time.monotonic()
        with pytest.raises(Px4LinkError, match=r"not quiescent after 0 s: pid \d+ thread \d+ \(python3?[^)]*\) state R"):
            busy.wait()
        assert 0.3 <= time.monotonic() - t0 < 2.0 and busy.spins > 0
    finally:
        for p in (sleeper, spinner):
            p.kill()
            p.wait()


def test_children_count_only_with_children():
    parent = subprocess.Popen([sys.executable, "-c", "import subprocess, sys, time\n"
                               "c = subprocess.Popen([sys.executable, '-c', 'while True: pass'])\n"
                               "print(c.pid, flush=True)\nwhile True: time.sleep(1)"],
                              stdout=subprocess.PIPE, text=True)
    child = None
    try:
        child = int(parent.stdout.readline())
        alone = Quiescence([parent.pid], timeout_s=1.0, children=False)
        alone._refresh()
        _until_asleep(alone)
        tree = Quiescence([parent.pid], timeout_s=0.3, children=True)
        with pytest.raises(Px4LinkError, match="state R"):
            tree.wait()
    finally:
        if child is not None:
            os.kill(child, signal.SIGKILL)
        parent.kill()
        parent.wait()


def test_a_fresh_udp_queue_is_busy_once_an_unread_one_is_not():
    """The sleeper holds a bound UDP socket it never reads: the first check after a datagram
    lands sees a new queue (busy), the next sees it unchanged (no reader: quiet)."""
    code = ("import socket, sys, time\ns = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
            "s.bind(('127.0.0.1', 0)); print(s.getsockname()[1], flush=True)\nwhile True: time.sleep(1)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        port = int(p.stdout.readline())
        q = Quiescence([p.pid], timeout_s=2.0)
        q._refresh()
        _until_asleep(q)
        tx.sendto(b"x" * 100, ("127.0.0.1", port))
        what = q.busy()
        assert what is not None and f"udp {port} <- 0" in what and "bytes unread" in what
        assert q.busy() is None
        tx.sendto(b"y" * 100, ("127.0.0.1", port))
        assert q.busy() is not None and q.busy() is None
    finally:
        tx.close()
        p.kill()
        p.wait()


def test_pin_cpu_puts_every_thread_found_on_that_cpu():
    p = _proc("import threading, time\nthreading.Thread(target=time.sleep, args=(60,)).start()\n"
              "while True: time.sleep(1)")
    try:
        time.sleep(0.5)
        cpu = max(os.sched_getaffinity(0))
        q = Quiescence([p.pid], pin_cpu=cpu)
        q.refresh()
        tids = [int(t) for t in os.listdir(f"/proc/{p.pid}/task")]
        assert len(tids) == 2
        assert all(os.sched_getaffinity(t) == {cpu} for t in tids)
    finally:
        p.kill()
        p.wait()


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs to tell pinned from unpinned")
def test_unpin_puts_every_thread_back_on_every_cpu_and_pins_no_new_one():
    """`pin_cpu` pins the sleeper's threads to one CPU; `unpin(all)` (quiescence_flight
    "unpinned" / "free" after the boot) gives them every CPU again and a later refresh keeps it so."""
    sleeper = _proc(_SLEEPER)
    cpus = os.sched_getaffinity(0)
    try:
        q = Quiescence([sleeper.pid], timeout_s=2.0, children=False, pin_cpu=max(cpus))
        q.refresh()
        assert os.sched_getaffinity(sleeper.pid) == {max(cpus)}
        q.unpin(cpus)
        q.refresh()
        assert os.sched_getaffinity(sleeper.pid) == cpus and q.pin_cpu is None
    finally:
        sleeper.kill()
        sleeper.wait()


def test_unknown_quiescence_flight_is_a_one_line_error():
    from mission.loader import parse_mission, read_yaml
    from mission import MISSION_DIR
    from sim.px4.session import Px4Sim
    m = parse_mission(read_yaml(MISSION_DIR / "hover_short.yaml"))
    with pytest.raises(ValueError, match=r"quiescence_flight must be one of full, unpinned, pinned, free, got 'boot'"):
        Px4Sim(m, 8, quiescence=True, quiescence_flight="boot")


_SIGNALLED_SLEEPER = ("import ctypes, signal, sys, time\n"
                      "if len(sys.argv) > 1: ctypes.CDLL(None).prctl(15, sys.argv[1].encode(), 0, 0, 0)\n"
                      "signal.signal(signal.SIGUSR1, lambda *a: None)\nprint('ready', flush=True)\n"
                      "while True: time.sleep(1)")


@pytest.mark.parametrize("name, counted", [(None, True), ("mavlink_rcv_if0", False)])
def test_a_thread_that_ran_between_the_two_passes_is_busy(name, counted):
    """A sleeper woken once (a signal: it runs its handler and sleeps again) between the strict
    check's two passes is asleep in both, yet it ran: busy, unless it is one of PX4's MAVLink
    receivers (they wake on their own wall-clock timeout); a single pass cannot tell."""
    p = subprocess.Popen([sys.executable, "-c", _SIGNALLED_SLEEPER] + ([name] if name else []),
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        q = Quiescence([p.pid], timeout_s=2.0, children=False)
        q.refresh()
        _until_asleep(q)
        assert q._scan(None) is None
        first = dict(q._switches)
        os.kill(p.pid, signal.SIGUSR1)
        time.sleep(0.2)                                   # handled, asleep again
        assert q._scan(None) is None                      # one pass: asleep, nothing to see
        what = q._scan(first)
        if counted:
            assert what is not None and what.endswith("ran during the check"), what
        else:
            assert what is None
        assert q.busy() is None and q.late_wakes == 0    # nothing ran since: both passes agree
    finally:
        p.kill()
        p.wait()
