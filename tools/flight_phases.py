"""Where a whole `fly(..., workers=W)` flight's wall time goes, per process and per stretch of
simulated time: wall, this process's CPU, every worker's CPU, and how long this process waited
at the tick barrier, booked every --bin-s simulated seconds.

    PYTHONPATH=. python tools/flight_phases.py MISSION.yaml [--workers 2] [--bin-s 5] [--out DIR]
                                               [--duration-s S] [--json out.json]

Nothing in production code is timed: `SimulatedSwarm.begin_tick` (the start of a tick) and
`WorkerStacks._wait` (this process blocked until a worker's reply is there) are wrapped from
outside. A worker's CPU is read from /proc/<pid>/stat (utime + stime, the kernel's clock ticks:
10 ms at 100 Hz, so a bin should hold a few wall seconds); its waiting is its wall minus its CPU,
true only while it has a core to itself (an idle machine). With --out the flight's outputs are
written as `swarmlift fly --out` writes them (timeseries.csv to compare byte for byte).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CLK_TCK = os.sysconf("SC_CLK_TCK")


def _proc_cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK      # utime, stime (fields 14, 15)


def measure(mission_file: str, workers, bin_s: float, out_dir, duration_s) -> dict:
    import swarmlift.stacks as stacks_mod
    from mission.loader import load_mission
    from sim.swarm import SimulatedSwarm
    from swarmlift.fly import fly

    m = load_mission(mission_file)
    marks: list[dict] = []
    state = {"wait_s": 0.0, "stacks": None, "next_t": 0.0}
    begin, wait, init = SimulatedSwarm.begin_tick, stacks_mod.WorkerStacks._wait, stacks_mod.WorkerStacks.__init__

    def mark(t_s: float) -> None:
        st = state["stacks"]
        pids = [p.pid for p in st.procs] if st is not None else []
        marks.append({"t_s": t_s, "wall_s": time.perf_counter(), "cpu_s": time.process_time(),
                      "wait_s": state["wait_s"], "workers_cpu_s": [_proc_cpu_s(p) for p in pids]})
        if len(marks) > 1:              # as it goes (a flight that ends early keeps its bins)
            print(json.dumps({"bin": _bin(marks[-2], marks[-1])}), flush=True)

    def begin_tick(self, *a, **kw):
        t = self.t_s
        if t >= state["next_t"] - 1e-9:
            mark(t)
            state["next_t"] += bin_s
        return begin(self, *a, **kw)

    def timed_wait(self, w):
        w0 = time.perf_counter()
        try:
            return wait(self, w)
        finally:
            state["wait_s"] += time.perf_counter() - w0

    def ws_init(self, *a, **kw):
        init(self, *a, **kw)
        state["stacks"] = self
        state["wait_s"] = 0.0

    SimulatedSwarm.begin_tick = begin_tick
    stacks_mod.WorkerStacks._wait = timed_wait
    stacks_mod.WorkerStacks.__init__ = ws_init
    load0 = os.getloadavg()[0]
    w0 = time.perf_counter()
    try:
        s = fly(m, out_dir=Path(out_dir) if out_dir else None, progress=False, duration_s=duration_s,
                workers=workers, stop_when_done=True)
    finally:
        SimulatedSwarm.begin_tick, stacks_mod.WorkerStacks._wait = begin, wait
        stacks_mod.WorkerStacks.__init__ = init
    total_wall = time.perf_counter() - w0
    ru = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    bins = [_bin(a, b) for a, b in zip(marks, marks[1:])]
    return {"mission": m.name, "robots": m.robot_count, "workers": workers, "load_1min_start": load0,
            "load_1min_end": os.getloadavg()[0], "sim_time_s": s["sim_time_s"], "wall_total_s": total_wall,
            "flight_wall_s": s.get("wall_time_s"), "user_cpu_s_self": ru[0].ru_utime,
            "user_cpu_s_children": ru[1].ru_utime, "sys_cpu_s": ru[0].ru_stime + ru[1].ru_stime,
            "bins": bins, "verdict": s.get("verdict"), "collisions": s.get("collisions")}


def _bin(a: dict, b: dict) -> dict:
    dt, wall = b["t_s"] - a["t_s"], b["wall_s"] - a["wall_s"]
    return {"from_s": a["t_s"], "to_s": b["t_s"], "wall_s": wall, "rtf": dt / wall if wall > 0 else None,
            "cpu_s": b["cpu_s"] - a["cpu_s"], "barrier_wait_s": b["wait_s"] - a["wait_s"],
            "workers_cpu_s": [y - x for x, y in zip(a["workers_cpu_s"], b["workers_cpu_s"])],
            "load_1min": os.getloadavg()[0]}


def show(r: dict) -> None:
    print(f"{r['mission']} ({r['robots']} robots), workers {r['workers']}: {r['sim_time_s']:.1f} s simulated in "
          f"{r['flight_wall_s']:.1f} s wall (flight; {r['wall_total_s']:.1f} s with outputs) = "
          f"{r['sim_time_s'] / r['flight_wall_s']:.3f}x; user CPU {r['user_cpu_s_self']:.1f} s here + "
          f"{r['user_cpu_s_children']:.1f} s workers; load {r['load_1min_start']:.2f} -> {r['load_1min_end']:.2f}")
    print(f"{'sim s':>11s} {'wall s':>7s} {'RTF':>6s} {'this CPU':>8s} {'its wait':>8s} {'worker CPU':>10s} "
          f"{'wk wait':>7s}   (s per bin; wk wait = wall - worker CPU)")
    for b in r["bins"]:
        wk = max(b["workers_cpu_s"]) if b["workers_cpu_s"] else 0.0
        print(f"{b['from_s']:5.1f}-{b['to_s']:5.1f} {b['wall_s']:7.2f} {b['rtf']:6.3f} {b['cpu_s']:8.2f} "
              f"{b['barrier_wait_s']:8.2f} {wk:10.2f} {b['wall_s'] - wk:7.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission")
    ap.add_argument("--workers", default="2")
    ap.add_argument("--bin-s", type=float, default=5.0)
    ap.add_argument("--duration-s", type=float, default=None)
    ap.add_argument("--out", default=None, help="write the flight's outputs here (as swarmlift fly --out)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    workers = "auto" if args.workers == "auto" else int(args.workers)
    r = measure(args.mission, workers, args.bin_s, args.out, args.duration_s)
    show(r)
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
