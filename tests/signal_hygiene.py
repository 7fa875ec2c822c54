"""The suite's signal hygiene: an autouse fixture (tests/conftest.py imports it) that fails the
test leaving the process's signal set-up changed. A plain module, so that it can also be loaded as
a plugin on its own (`-p signal_hygiene`, tests/test_signal_hygiene.py)."""
from __future__ import annotations

import signal
import threading

import pytest


_WATCHED_SIGNALS = tuple(getattr(signal, n) for n in
                         ("SIGINT", "SIGTERM", "SIGHUP", "SIGALRM", "SIGCHLD", "SIGPIPE"))


def _signal_state():
    """This process's signal set-up as a test may change it: the Python-level handler of each
    watched signal, the main thread's blocked-signal mask, the wakeup fd and the real-time
    interval timer (an alarm left running fires inside a later test)."""
    handlers = {sig: signal.getsignal(sig) for sig in _WATCHED_SIGNALS}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    fd = signal.set_wakeup_fd(-1)
    signal.set_wakeup_fd(fd)
    return handlers, mask, fd, signal.getitimer(signal.ITIMER_REAL)


def _pytest_timeouts(handler) -> bool:
    """`handler` is pytest-timeout's SIGALRM handler: SIGALRM and the alarm are pytest-timeout's for
    this test (it resets them to SIG_DFL itself when a failing test enters pytest_exception_interact)."""
    return getattr(handler, "__module__", None) == "pytest_timeout"


@pytest.fixture(autouse=True)
def signals_left_as_found(request):
    """Fails the test that leaves a signal handler, the signal mask, the wakeup fd or an alarm
    changed (and puts them back): a handler left behind by one test changed how Ctrl-C / SIGTERM
    reach a later one (tests/test_workers.py's in-process signal tests failed in the full suite
    only). Only in the main thread: signal handlers can be set nowhere else."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = _signal_state()
    yield
    handlers, mask, fd, timer = before
    now_h, now_mask, now_fd, now_timer = _signal_state()
    watched = [s for s in _WATCHED_SIGNALS
               if not (s == signal.SIGALRM and _pytest_timeouts(handlers[s]))]
    changed = [f"{signal.Signals(s).name}: {handlers[s]!r} -> {now_h[s]!r}" for s in watched if now_h[s] != handlers[s]]
    for s in watched:
        if now_h[s] != handlers[s] and handlers[s] is not None:
            signal.signal(s, handlers[s])
    if now_mask != mask:
        changed.append(f"blocked signals {sorted(mask)} -> {sorted(now_mask)}")
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    if now_fd != fd:
        changed.append(f"wakeup fd {fd} -> {now_fd}")
        signal.set_wakeup_fd(fd)
    if now_timer[0] > 0 and timer[0] == 0 and not _pytest_timeouts(handlers[signal.SIGALRM]):
        changed.append(f"an alarm left running ({now_timer[0]:.1f} s to go)")
        signal.setitimer(signal.ITIMER_REAL, 0)
    if changed:
        pytest.fail(f"{request.node.nodeid} left the process's signal set-up changed: " + "; ".join(changed),
                    pytrace=False)
