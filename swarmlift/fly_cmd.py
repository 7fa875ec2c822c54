"""`swarmlift fly [MISSION] [--out DIR] [--seed N] [--duration S] [--gui] [--live] [--autopilot {model,px4}] [--px4 DIR] [--px4-quiescence] [--workers N|auto]`

Exit codes: 0 success criteria met; 1 the flight ran and failed them (or was interrupted);
2 bad input (mission file, arguments, existing output directory); 3 the simulation could not be
built or crashed (a short message, no traceback; SWARMLIFT_DEBUG=1 shows it).
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import os
import sys
import traceback
from pathlib import Path

from mission import DEFAULT_MISSION, MISSION_DIR
from mission.loader import MissionError, load_mission


def add_arguments(p) -> None:
    p.add_argument("mission", nargs="?", default=None,
                   help=f"mission YAML file or the name of one in mission/ (default: {DEFAULT_MISSION.stem})")
    p.add_argument("--out", type=Path, default=None, help="output directory (default: runs/<mission>-<time>/)")
    p.add_argument("--seed", type=int, default=None, help="override the mission's seed")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="override the mission's duration (s)")
    p.add_argument("--gui", action="store_true", help="open PyBullet's GUI (paced to real time)")
    p.add_argument("--live", action="store_true", help="stream telemetry to a rerun viewer while flying")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--autopilot", choices=("model", "px4"), default="model",
                   help="model: the PX4-style autopilot model; px4: real PX4 SITL instances in lockstep (docs/PX4.md)")
    p.add_argument("--px4", default=None, metavar="DIR",
                   help="PX4 SITL runtime (bin/px4, etc/) for --autopilot px4 (default: $SWARMLIFT_PX4)")
    p.add_argument("--px4-quiescence", action="store_true",
                   help="with --autopilot px4: wait for every PX4 thread to sleep before each step, PX4 on one "
                        "CPU; the same seed then flew the same flight in every repeat measured (slower; docs/PX4.md \"Determinism\")")
    p.add_argument("--workers", default="1", metavar="N|auto",
                   help="run the flight stacks in N groups, all but one in worker processes (auto: one per "
                        "usable core); the flight is identical for any N (default 1: all in this process)")


def resolve_mission_path(arg: str | None) -> Path:
    if arg is None:
        return DEFAULT_MISSION
    p = Path(arg)
    if not p.exists() and not p.suffix and (MISSION_DIR / f"{arg}.yaml").is_file():
        return MISSION_DIR / f"{arg}.yaml"
    return p


def _err(msg: str) -> None:
    print(f"swarmlift fly: {msg}", file=sys.stderr)


def run(args) -> int:
    path = resolve_mission_path(args.mission)
    try:
        mission = load_mission(path)
    except MissionError as err:
        from swarmlift.options import mission_refusal
        print(mission_refusal("fly", path, err), file=sys.stderr)
        return 2
    from swarmlift import options
    try:
        options.number(args.duration, "--duration", gt=0, le=36000)
        options.seed(args.seed)
        out = options.out_dir(args.out) if args.out is not None else None
        workers = _workers(args.workers)
        if args.px4_quiescence and args.autopilot != "px4":
            raise options.OptionError("--px4-quiescence needs --autopilot px4")
        if args.autopilot == "px4":
            if workers not in (1, "auto"):
                raise options.OptionError(f"--workers {args.workers}: stack workers need the model autopilot's "
                                          "lockstep pipes; with --autopilot px4 use --workers 1")
            workers = 1                          # "auto" with PX4: the PX4 instances use the cores
    except options.OptionError as err:
        _err(str(err))
        return 2
    if args.autopilot == "px4":
        from sim.px4.runtime import Px4NotFound, find_px4
        try:
            find_px4(args.px4)
        except Px4NotFound as err:
            _err(f"--autopilot px4: {err}")
            return 2
    with _sigterm_interrupts():
        if out is None:
            stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
            out = Path("runs") / f"{mission.name}-{stamp}"
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            _err(f"--out {out}: exists and is not an empty directory")
            return 2

        try:
            from swarmlift.fly import fly
            s = fly(mission, out, args.seed, progress=not args.no_progress, duration_s=args.duration,
                    gui=args.gui, live=args.live, autopilot=args.autopilot, px4=args.px4, workers=workers,
                    px4_quiescence=args.px4_quiescence)
        except KeyboardInterrupt:
            _err("interrupted before the flight started")
            return 1
        except Exception as err:
            if os.environ.get("SWARMLIFT_DEBUG"):
                traceback.print_exc()
            _err(f"the simulation failed: {type(err).__name__}: {err}")
            return 3
        _print_summary(s)
        if s.get("error"):
            _err(f"the flight stopped on an error: {s['error']} (outputs kept in {s.get('out_dir')})")
            return 3
        return 0 if s["success"] else 1


def _workers(text: str) -> int | str:
    """--workers: "auto" or an integer >= 1 (a clear error otherwise)."""
    from swarmlift import options
    if text == "auto":
        return "auto"
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1 or str(n) != text.strip():
        raise options.OptionError(f"--workers {text}: expected an integer >= 1 or 'auto'")
    return n


@contextlib.contextmanager
def _sigterm_interrupts():
    """`with` it, SIGTERM and SIGHUP end the flight like Ctrl-C (outputs written, no partial folder
    left, PX4 instances stopped and their working directories removed; Python's default would exit
    without any cleanup); on leaving, the handlers the process had are back (`run` is also called
    in-process: cli.main)."""
    import signal

    def stop(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")
    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def _fmt(x, unit="", nd=2):
    return "n/a" if x is None else f"{x:.{nd}f}{unit}"


def _print_summary(s: dict) -> None:
    te = s["tracking_error_m"]
    print(f"{s['mission']}: {'SUCCESS' if s['success'] else 'FAILED'}"
          f"{' (interrupted)' if s['interrupted'] else ''}")
    print(f"  delivered {s['delivered']}  delivery error {_fmt(s['delivery_error_m'], ' m')}  "
          f"payload dropped {s['payload_dropped']}  collisions {s['collisions']}")
    print(f"  tracking error median {_fmt(te['median'], ' m')}  p95 {_fmt(te['p95'], ' m')}  max {_fmt(te['max'], ' m')}")
    tens = "  ".join(f"{r['robot']}: {_fmt(r['tension_n']['mean'], '', 1)}" for r in s["robots"][:10])
    more = " ..." if len(s["robots"]) > 10 else ""
    print(f"  mean tension (N) {tens}{more}  balance {_fmt(s['tension_balance'])}")
    print(f"  min separation {_fmt(s['min_separation_m'], ' m')}  max tilt {_fmt(s['max_tilt_deg'], ' deg', 1)}")
    print(f"  {s['sim_time_s']:.1f} s simulated in {s['wall_time_s']:.1f} s ({_fmt(s['realtime_factor'], 'x real time')})")
    for f in s["failed_criteria"]:
        print(f"  failed: {f}")
    if s.get("out_dir"):
        print(f"  report: {s['out_dir']}  (view: swarmlift inspect {s['out_dir']})")
