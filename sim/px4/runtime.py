"""PX4 SITL processes: find a PX4 runtime, start one instance per robot, stop them all.

A runtime is a directory with `bin/px4` and `etc/init.d-posix/rcS` (a px4_sitl_default build's
`build/px4_sitl_default` or an installed copy such as the one `run-px4-sitl` sits in). It is
given by an option or the environment variable SWARMLIFT_PX4.

Each instance runs in its own temporary working directory (PX4 writes eeprom/, log/ and
dataman there), with a private shim of the runtime:
- `bin/`: symlinks `px4` and `px4-<module>` -> the runtime's px4 (rcS calls modules as
  `px4-<module>`; copies of a build often carry those symlinks flattened into text files), and
  `px4-alias.sh`;
- `etc/`: symlinks to the runtime's etc entries, with `init.d-posix/airframes/` extended by
  swarmlift's airframe file (sim/px4/params.py), so PX4 boots with SYS_AUTOSTART = that id.
px4 runs in its own session (process group) so that it, its /bin/sh rcS and the px4-<module>
clients end together: SIGINT first (an orderly shutdown once the simulator is connected), then
SIGKILL to the group.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ENV_VAR = "SWARMLIFT_PX4"
SIM_TCP_BASE = 4560           # PX4 instance N connects to TCP 4560+N (we listen)
OFFBOARD_LOCAL_BASE = 14580   # PX4 binds UDP 14580+N for its onboard/offboard MAVLink link ...
OFFBOARD_REMOTE_BASE = 14540  # ... and sends to 14540+N (14549 for N > 9)
GCS_LOCAL_BASE = 18570
MAX_INSTANCE = 9              # beyond 9 PX4 v1.12 sends every instance's offboard link to 14549


class Px4NotFound(RuntimeError):
    """No PX4 runtime at the given path / SWARMLIFT_PX4."""


@dataclass(frozen=True)
class Px4Runtime:
    """A PX4 SITL runtime directory (bin/px4, etc/)."""
    root: Path

    @property
    def px4(self) -> Path:
        return self.root / "bin" / "px4"

    @property
    def etc(self) -> Path:
        return self.root / "etc"


def find_px4(path: str | os.PathLike | None = None) -> Px4Runtime:
    """The runtime at `path`, else at $SWARMLIFT_PX4; Px4NotFound (saying what is missing) otherwise."""
    raw = path if path is not None else os.environ.get(ENV_VAR)
    if not raw:
        raise Px4NotFound(f"no PX4 runtime: pass --px4 DIR or set {ENV_VAR}=DIR "
                          "(a PX4 SITL build directory with bin/px4 and etc/init.d-posix/rcS)")
    root = Path(raw).expanduser().resolve()
    rt = Px4Runtime(root)
    missing = [str(p) for p in (rt.px4, rt.etc / "init.d-posix" / "rcS") if not p.is_file()]
    if missing:
        raise Px4NotFound(f"{root} is not a PX4 SITL runtime: missing {', '.join(missing)}")
    if not os.access(rt.px4, os.X_OK):
        raise Px4NotFound(f"{rt.px4} is not executable")
    return rt


def offboard_remote_port(instance: int) -> int:
    """UDP port PX4 instance N sends its offboard (onboard API) link to: 14540+N (14549 if N > 9)."""
    return OFFBOARD_REMOTE_BASE + instance if instance <= 9 else 14549


def _port_free(kind: int, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def instance_free(n: int) -> bool:
    """Nothing else uses instance number n: its lock file is not held and its ports are free
    (simulator TCP, offboard and GCS UDP on both ends)."""
    lock = Path(f"/tmp/px4_lock-{n}")
    if lock.exists() and not _lock_free(lock):
        return False
    return (_port_free(socket.SOCK_STREAM, SIM_TCP_BASE + n)
            and all(_port_free(socket.SOCK_DGRAM, p) for p in
                    (OFFBOARD_LOCAL_BASE + n, offboard_remote_port(n), GCS_LOCAL_BASE + n)))


def _lock_free(lock: Path) -> bool:
    """PX4 holds /tmp/px4_lock-N with lockf while it runs."""
    import fcntl
    try:
        with open(lock, "a+") as f:
            try:
                fcntl.lockf(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                return False
            fcntl.lockf(f, fcntl.LOCK_UN)
    except OSError:
        return False
    return True


CLAIM_PATH = "/tmp/swarmlift-px4-claim-{n}.lock"


class InstanceClaims:
    """`count` free instance numbers reserved for this process until `release()` (or its exit):
    each number's claim file is held with flock, taken before the number is checked free, so two
    flights started at the same moment never pick the same number (a check alone races: both see
    it free before either PX4 holds its lock and ports). RuntimeError if fewer than `count` can
    be claimed in start..MAX_INSTANCE."""

    def __init__(self, count: int, start: int = 0):
        import fcntl
        self.numbers: list[int] = []
        self._files = []
        for n in range(start, MAX_INSTANCE + 1):
            if len(self.numbers) == count:
                break
            try:
                f = open(CLAIM_PATH.format(n=n), "a+")
            except OSError:
                continue
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            if instance_free(n):
                self.numbers.append(n)
                self._files.append(f)
            else:
                f.close()                                # closing drops the flock
        if len(self.numbers) < count:
            got = list(self.numbers)
            self.release()
            raise RuntimeError(f"need {count} free PX4 instance numbers, could claim {got} in {start}..{MAX_INSTANCE} "
                               "(claimed by another swarmlift flight, lock /tmp/px4_lock-N held or ports "
                               "4560+N / 14540+N / 14580+N / 18570+N in use)")

    def release(self) -> None:
        for f in self._files:
            f.close()
        self._files = []


def build_shim(rt: Px4Runtime, workdir: Path, airframe_id: int, airframe_name: str, airframe_text: str) -> Path:
    """Write bin/ and etc/ shims for `rt` into `workdir`; returns the shim's px4 path."""
    bin_dir = workdir / "bin"
    bin_dir.mkdir()
    (bin_dir / "px4").symlink_to(rt.px4)
    for entry in (rt.root / "bin").iterdir():
        name = entry.name
        if name.startswith("px4-") and not name.endswith(".sh"):
            (bin_dir / name).symlink_to("px4")
        elif name.endswith(".sh"):
            (bin_dir / name).symlink_to(entry.resolve())
    etc = workdir / "rootfs_etc"
    etc.mkdir()
    for entry in rt.etc.iterdir():
        if entry.name != "init.d-posix":
            (etc / entry.name).symlink_to(entry.resolve())
    posix = etc / "init.d-posix"
    posix.mkdir()
    for entry in (rt.etc / "init.d-posix").iterdir():
        if entry.name != "airframes":
            (posix / entry.name).symlink_to(entry.resolve())
    frames = posix / "airframes"
    frames.mkdir()
    for entry in (rt.etc / "init.d-posix" / "airframes").iterdir():
        (frames / entry.name).symlink_to(entry.resolve())
    (frames / f"{airframe_id}_{airframe_name}").write_text(airframe_text)
    return bin_dir / "px4"


class Px4Instance:
    """One running px4 (instance number `n`) in its own working directory. `stop()` ends it and
    its whole process group; `workdir` (logs, parameters) is removed unless `keep_workdir`."""

    def __init__(self, rt: Px4Runtime, n: int, airframe_id: int, airframe_name: str, airframe_text: str,
                 *, keep_workdir: bool = False):
        self.n = int(n)
        self.keep_workdir = keep_workdir
        self.workdir = Path(tempfile.mkdtemp(prefix=f"swarmlift-px4-{n}-"))
        self.proc: subprocess.Popen | None = None
        try:
            px4 = build_shim(rt, self.workdir, airframe_id, airframe_name, airframe_text)
            env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_")}
            env["PX4_SIM_MODEL"] = airframe_name
            self.log_path = self.workdir / "px4.out"
            with open(self.log_path, "wb") as out:
                self.proc = subprocess.Popen(
                    [str(px4), "-d", "-i", str(self.n), "-s", "etc/init.d-posix/rcS", str(self.workdir / "rootfs_etc")],
                    cwd=self.workdir, env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                    start_new_session=True, preexec_fn=_die_with_parent)
        except BaseException:
            self.stop()
            raise

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def output(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def ulogs(self) -> list[Path]:
        """PX4's ULog files of this instance (log/<date>/*.ulg)."""
        return sorted((self.workdir / "log").rglob("*.ulg"))

    def stop(self, grace_s: float = 3.0, remove_workdir: bool = True) -> None:
        """SIGINT (orderly shutdown), wait up to grace_s, then SIGKILL the process group; the
        working directory goes too unless keep_workdir or not remove_workdir."""
        p = self.proc
        if p is not None:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
                try:
                    p.wait(timeout=grace_s)
                except subprocess.TimeoutExpired:
                    pass
            try:
                os.killpg(p.pid, signal.SIGKILL)     # the group: rcS shell, px4-<module> clients
            except (ProcessLookupError, PermissionError):
                pass
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
            self.proc = None
        if remove_workdir:
            self.remove_workdir()

    def remove_workdir(self) -> None:
        if not self.keep_workdir and self.workdir.exists():
            shutil.rmtree(self.workdir, ignore_errors=True)

    def keep_ulogs(self, dest: Path) -> list[Path]:
        """Copy this instance's ULog files into dest (named px4-<n>-<file>); returns the copies."""
        out = []
        dest.mkdir(parents=True, exist_ok=True)
        for f in self.ulogs():
            target = dest / f"px4-{self.n}-{f.name}"
            shutil.copy2(f, target)
            out.append(target)
        return out


def _die_with_parent() -> None:
    """In the child before exec: SIGKILL when the process that started px4 dies (Linux prctl
    PR_SET_PDEATHSIG), so a crashed or killed simulator leaves no px4 behind."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)
    except OSError:
        pass


def wait_until(pred, timeout_s: float, poll_s: float = 0.01) -> bool:
    """Poll pred() on the wall clock (process management only, never simulation logic)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(poll_s)
    return bool(pred())
