"""`swarmlift campaign [GRID.yaml] [--preset fig5|faults] [--repeats N] [--out DIR] [--workers N]
[--dask ADDRESS] [--duration S] [--methods A,B]`: fly a benchmark grid and write runs.csv, results.md and plots."""
from __future__ import annotations

import os
import re
import sys
import time
from pathlib import Path

from swarmlift.campaign.analysis import write_report
from swarmlift.campaign.grid import GridError, expand, load_grid
from swarmlift.campaign.runner import resolve_run_fn, run_campaign

PRESET_DIR = Path(__file__).resolve().parents[2] / "mission" / "campaigns"
_DASK_ADDRESS = re.compile(r"^(tcp|tls|ucx|inproc)://[A-Za-z0-9.\-\[\]:_/]+$|^[A-Za-z0-9.\-]+:[0-9]{1,5}$")
PRESETS = {"fig5": PRESET_DIR / "fig5.yaml", "faults": PRESET_DIR / "faults.yaml"}


def add_arguments(p) -> None:
    p.add_argument("grid", nargs="?", help="grid YAML (default: the --preset, fig5)")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None, help="built-in grid (default fig5)")
    p.add_argument("--methods", default=None,
                   help="comma-separated methods to fly (default: the grid's; a grid without methods: all)")
    p.add_argument("--repeats", type=int, default=None, help="repeats per cell (default: the grid's)")
    p.add_argument("--out", default=None, help="output directory (default campaigns/<grid name>)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="local worker processes (0 = run in this process)")
    p.add_argument("--dask", default=os.environ.get("DASK_SCHEDULER_ADDRESS"),
                   help="Dask scheduler address (default $DASK_SCHEDULER_ADDRESS); runs there instead")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per flight")
    p.add_argument("--run-fn", default=None, help="module:function run function (default: real flights)")
    p.add_argument("--retry-failed", action="store_true", help="fly again the runs recorded with an error")
    p.add_argument("--save-runs", action="store_true", help="write each flight's report under OUT/runs/")
    p.add_argument("--report-only", action="store_true", help="rebuild results.md and plots from runs.csv")
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    if args.grid and args.preset:
        print("swarmlift campaign: give a grid file or --preset, not both", file=sys.stderr)
        return 2
    from swarmlift import options
    path = Path(args.grid) if args.grid else PRESETS[args.preset or "fig5"]
    try:
        grid = load_grid(path, None if args.methods is None else [m.strip() for m in args.methods.split(",")])
        if args.repeats is not None and not 1 <= args.repeats <= 100_000:
            raise options.OptionError(f"--repeats: must be 1..100000, got {args.repeats}")
        if not 0 <= args.workers <= 1024:
            raise options.OptionError(f"--workers: must be 0..1024 (0: this process), got {args.workers}")
        options.number(args.duration, "--duration", gt=0, le=36000)
        if args.dask and not _DASK_ADDRESS.match(args.dask):
            raise options.OptionError(f"--dask: must be a scheduler address such as tcp://host:8786, got {args.dask!r}")
        run_fn = resolve_run_fn(args.run_fn)
        out = options.out_dir(args.out or Path("campaigns") / grid.name)
        if args.report_only and not (out / "runs.csv").is_file():
            raise options.OptionError(f"--report-only: no {out / 'runs.csv'} to report on")
        out.mkdir(parents=True, exist_ok=True)
    except ValueError as err:              # GridError, OptionError, a bad --run-fn
        print(f"swarmlift campaign: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"swarmlift campaign: --out {args.out}: cannot create ({err.strerror or err})", file=sys.stderr)
        return 2
    csv_path = out / "runs.csv"
    if not args.report_only:
        specs = expand(grid, duration_s=args.duration, repeats=args.repeats,
                       out_root=out if args.save_runs else None)
        where = f"Dask at {args.dask}" if args.dask else (
            "this process" if args.workers <= 0 else f"{args.workers} local processes")
        print(f"campaign {grid.name}: {len(specs)} flights, {where}, results in {out}")
        t0 = time.perf_counter()
        try:
            st = run_campaign(specs, csv_path, run_fn=run_fn, workers=args.workers,
                              dask_address=args.dask, progress=not args.no_progress,
                              retry_failed=args.retry_failed)
        except KeyboardInterrupt:
            print(f"\ninterrupted; finished flights are in {csv_path}; rerun the same command to resume",
                  file=sys.stderr)
            return 130
        except (OSError, TimeoutError) as err:           # the Dask scheduler cannot be reached
            print(f"swarmlift campaign: --dask {args.dask}: {type(err).__name__}: {err}", file=sys.stderr)
            return 2
        wall = time.perf_counter() - t0
        print(f"flown {st['ran']} (failed {st['failed']}), skipped {st['skipped']} already done, "
              f"wall {wall:.1f} s")
    order = [(fac, str(lv.get("label"))) for fac, levels in grid.factors.items() for lv in levels]
    rep = write_report(csv_path, out, kind=grid.kind, paper_ratio=grid.paper_ratio, title=f"Campaign {grid.name}",
                       order=order)
    print((out / "results.md").read_text())
    for p in rep.get("plots", []):
        print(f"plot: {p}")
    return 0
