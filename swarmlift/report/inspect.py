"""`swarmlift inspect RUN_DIR`: open a run's telemetry.rrd in the rerun viewer, or print the
exact command when there is no display (or no viewer binary)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path


def add_arguments(p) -> None:
    p.add_argument("run_dir", help="a run directory written by `swarmlift fly` (or a .rrd file)")
    p.add_argument("--print-only", action="store_true", help="only print the viewer command")


def has_display() -> bool:
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_command(rrd: Path) -> list[str]:
    exe = shutil.which("rerun")
    return [exe, str(rrd)] if exe else [sys.executable, "-m", "rerun", str(rrd)]


def run(args) -> int:
    p = Path(args.run_dir)
    rrd = p if p.suffix == ".rrd" else p / "telemetry.rrd"
    if not rrd.is_file():
        print(f"swarmlift inspect: no telemetry.rrd in {p}", file=sys.stderr)
        return 2
    cmd = viewer_command(rrd.resolve())
    shown = " ".join(cmd)
    if args.print_only or not has_display():
        print(f"no display here; open the recording with:\n  {shown}")
        return 0
    try:
        subprocess.Popen(cmd, start_new_session=True)
    except OSError as err:
        print(f"could not start the viewer ({err}); run:\n  {shown}", file=sys.stderr)
        return 1
    print(f"opened {rrd} ({shown})")
    return 0
