"""The suite's signal-hygiene fixture (tests/signal_hygiene.py) fails a test that leaves a handler,
the signal mask or an alarm changed, names what changed, and puts it back for the next test."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent

LEAKY = '''
import signal

import pytest

def test_leaves_sigterm():
    signal.signal(signal.SIGTERM, lambda *a: None)

def test_sees_sigterm_back():
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL

def test_blocks_sigint():
    signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGINT])

def test_sees_sigint_unblocked():
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])

def test_leaves_an_alarm():
    signal.alarm(50)

def test_sees_no_alarm():
    assert signal.getitimer(signal.ITIMER_REAL)[0] == 0

def test_restores_what_it_changes():
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGINT, old)

@pytest.mark.timeout(60)
def test_fails_under_pytest_timeout():      # pytest-timeout resets SIGALRM itself: not this test's leak
    assert False
'''


def test_the_fixture_fails_each_leaking_test_and_restores_for_the_next(tmp_path):
    (tmp_path / "test_leaky.py").write_text(LEAKY)
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "signal_hygiene",
                        "--rootdir", str(tmp_path), "-c", "/dev/null", str(tmp_path / "test_leaky.py")],
                       capture_output=True, text=True, timeout=120, env={"PYTHONPATH": str(TESTS), "PATH": ""})
    out = r.stdout
    assert r.returncode == 1, out + r.stderr
    assert "1 failed, 7 passed, 3 errors" in out, out
    assert "test_fails_under_pytest_timeout left" not in out
    assert "test_leaves_sigterm left the process's signal set-up changed: SIGTERM: <Handlers.SIG_DFL: 0> -> " in out
    assert "test_blocks_sigint left the process's signal set-up changed: blocked signals [] -> [<Signals.SIGINT: 2>]" in out
    assert "test_leaves_an_alarm left the process's signal set-up changed: an alarm left running (50.0 s to go)" in out


def test_swarmlift_fly_in_process_turns_sigterm_into_ctrl_c_only_while_it_runs(monkeypatch, tmp_path):
    """`swarmlift fly` (cli.main in this process): SIGTERM / SIGHUP raise KeyboardInterrupt while
    the flight runs, and the process's own handlers are back afterwards (they were left installed)."""
    import signal

    import swarmlift.fly
    from swarmlift.cli import main
    seen = {}

    def interrupted(*a, **kw):
        for sig in (signal.SIGTERM, signal.SIGHUP):
            seen[sig] = signal.getsignal(sig)
        raise KeyboardInterrupt
    monkeypatch.setattr(swarmlift.fly, "fly", interrupted)
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGHUP)}
    assert main(["fly", "hover_short", "--out", str(tmp_path / "run"), "--no-progress"]) == 1
    assert all(callable(h) and h not in (signal.SIG_DFL, signal.SIG_IGN) for h in seen.values()) and len(seen) == 2
    with pytest.raises(KeyboardInterrupt, match="signal 15"):
        seen[signal.SIGTERM](signal.SIGTERM, None)
    assert {sig: signal.getsignal(sig) for sig in before} == before
