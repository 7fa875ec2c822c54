"""Real-time factor of lockstep flights on real PX4 SITL, by number of instances, and same-seed repeats.

    SWARMLIFT_PX4=DIR PYTHONPATH=. nice -n 10 python tools/bench_px4.py [--instances 1 3 5 10]
                                  [--duration 14] [--repeat 1] [--seed 8] [--json out.json]
                                  [--no-boot] [--barrier] [--quiescence [--quiescence-flight full|unpinned|pinned|free]]

Each flight is `swarmlift fly --autopilot px4` (swarmlift.fly.fly, no outputs written) of
hover_short with N free robots (cables not hooked, on a ring wide enough for N) for --duration s
of the mission's time base (+ PX4_STARTUP_ALLOWANCE_S: take-off, then the stacks' offboard lift
reference; PX4's boot to an EKF2 home runs before t = 0, the world frozen, unless --no-boot;
--barrier adds the per-tick TIMESYNC barrier). Prints per flight: simulated and wall seconds (PX4
boot included, its PX4 time not in the simulated seconds), the real-time factor, CPU seconds of this process and of the PX4 children
(getrusage), and the 1-min load average before and after. With --repeat k, every flight of an
instance count (also one listed twice) is compared with its first: the largest difference of any summary number
(wall-time fields excluded) and of the stacks' phase-change times.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mission import MISSION_DIR
from mission.loader import parse_mission, read_yaml
from swarmlift.fly import fly, px4_swarm_factory
from swarmlift.options import OptionError, number

WALL_FIELDS = {"wall_time_s", "realtime_factor", "out_dir"}


def free_robots(n: int, duration_s: float, seed: int):
    d = read_yaml(MISSION_DIR / "hover_short.yaml")
    d.update(name=f"px4_bench_{n}", duration_s=duration_s, seed=seed)
    d["robots"] = {"list": [{"attached": False}] * n, "ring_radius_m": max(1.2, 0.35 * n)}
    d["success"] = {"require_delivery": False}
    return parse_mission(d)


def numbers(x, path=""):
    """{path: value} of every number in a summary (lists and dicts flattened)."""
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return {}
    if isinstance(x, (int, float)):
        return {path: float(x)}
    items = x.items() if isinstance(x, dict) else enumerate(x)
    out = {}
    for k, v in items:
        if k not in WALL_FIELDS and k != "events":
            out.update(numbers(v, f"{path}.{k}"))
    return out


def phases(s):
    return [(e["robot"], e["text"], e["t_s"]) for e in s["events"] if e["type"] == "stack" and " -> " in e["text"]]


def compare(a: dict, b: dict) -> dict:
    na, nb = numbers(a), numbers(b)
    diffs = {k: abs(na[k] - nb[k]) for k in na if k in nb}
    worst = max(diffs, key=diffs.get) if diffs else None
    pa, pb = phases(a), phases(b)
    same_phases = [(r, t) for r, t, _ in pa] == [(r, t) for r, t, _ in pb]
    return {"identical": not any(diffs.values()) and pa == pb and na.keys() == nb.keys(),
            "fields_differing": sum(1 for v in diffs.values() if v), "fields": len(diffs),
            "largest": worst, "largest_diff": diffs.get(worst),
            "phase_order_same": same_phases,
            "phase_time_max_diff_s": (max(abs(x[2] - y[2]) for x, y in zip(pa, pb)) if same_phases and pa else None)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, nargs="+", default=[1, 3, 5, 10])
    ap.add_argument("--duration", type=float, default=14.0, help="s of the mission time base (> transport_start_s 9)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--seed", type=int, default=8)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--no-boot", action="store_true", help="PX4 boots on wall time, the world stepping (as before the frozen-world boot)")
    ap.add_argument("--barrier", action="store_true", help="a per-tick TIMESYNC barrier on the offboard links")
    ap.add_argument("--quiescence", action="store_true", help="wait for every PX4 thread to sleep before each step")
    ap.add_argument("--quiescence-flight", choices=("full", "unpinned", "pinned", "free"), default="full",
                    help="with --quiescence: what of it stays after the boot (sim/px4/quiescence.FLIGHT_MODES)")
    a = ap.parse_args()
    try:
        number(a.duration, "--duration", gt=0.0, le=36000.0)
    except OptionError as err:
        print(f"bench_px4: {err}", file=sys.stderr)
        return 2
    make_swarm = px4_swarm_factory(None, None, boot=not a.no_boot, barrier=a.barrier, quiescence=a.quiescence,
                                   quiescence_flight=a.quiescence_flight)
    rows, firsts = [], {}
    for n in a.instances:
        for r in range(a.repeat):
            load0 = os.getloadavg()[0]
            ru0, ch0 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
            w0 = time.perf_counter()
            s = fly(free_robots(n, a.duration, a.seed), None, progress=False, autopilot="px4", make_swarm=make_swarm)
            wall = time.perf_counter() - w0
            ru1, ch1 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
            row = {"instances": n, "repeat": r, "sim_s": round(s["sim_time_s"], 3), "wall_s": round(wall, 1),
                   "rtf": round(s["sim_time_s"] / wall, 3),
                   "cpu_python_s": round(ru1.ru_utime + ru1.ru_stime - ru0.ru_utime - ru0.ru_stime, 1),
                   "cpu_px4_s": round(ch1.ru_utime + ch1.ru_stime - ch0.ru_utime - ch0.ru_stime, 1),
                   "load1_before": round(load0, 1), "load1_after": round(os.getloadavg()[0], 1),
                   "boot": not a.no_boot, "barrier": a.barrier, "quiescence": a.quiescence,
                   "quiescence_flight": a.quiescence_flight if a.quiescence else None,
                   "error": s.get("error"), "phases": phases(s)}
            if n not in firsts:
                firsts[n] = s
            else:
                row["vs_first"] = compare(firsts[n], s)
            rows.append(row)
            print(json.dumps({k: v for k, v in row.items() if k != "phases"}), flush=True)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
