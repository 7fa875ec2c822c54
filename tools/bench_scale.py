"""Scale benchmark: full-stack real-time factor, the bare-PyBullet floor and where the time goes,
at 6, 10, 100 and 500 robots, in one run.

    PYTHONPATH=. python tools/bench_scale.py [--sizes 6 10 100 500] [--sim-s 12 12 3 2]
                                             [--no-floor] [--no-breakdown] [--profile] [--json out.json]
                                             [--workers N|auto]
                                             [--gpd-python VENV/bin/python] [--gpd-max 100]

Full stack: `swarmlift.fly.fly(mission, out_dir=None, duration_s=...)` exactly as a campaign
worker flies (world + autopilot bank + MAVLink endpoints and links over memory pipes + sensors +
perception + the dissipative law + recorder), no files written. Missions: up to 10 robots the
Fig. 5 base mission (mission/campaigns/fig5_base.yaml) with `robots.count` set (ring radius kept
>= 1.17 m between neighbours, 0.5 kg of payload per robot); above 10 the `swarm_500` mission
(mission/swarm_500.yaml: disc layout, geometric sensors) with `robots.count` set, 1 kg per robot
and cables long enough that no design cable leans more than r / L = 0.75 (as in swarm_500). The flights start on the ground, so a few simulated seconds
measure take-off (the full stack is already complete then: every part runs every tick).

Real-time factor = simulated s / wall s of the flight (start-up excluded, reported apart), and the
same per CPU s (time.process_time): the machine is shared, so the CPU figure is the steadier one;
the 1-minute load average is printed before each size.

Breakdown (per control tick, wall and CPU): the parts' entry points are wrapped from outside (no
timer in production code); a wrapped call inside another wrapped call is taken out of its parent,
so the rows add up to the flight. Rows as tools/bench_flight.py (world excl. bank, bank,
endpoints = vehicle-side MAVLink decode of commands + encode of telemetry, link poll = companion-side
decode, link send = companion-side encode, sensors, perception, controller, agent rest, recorder,
other = fly.py's loop) plus start-up: plans (flightstack.plan.build_plan for every robot), swarm
(SimulatedSwarm.lockstep: world, bank, endpoints, sensors), agents (the rest of building the
stacks). Wrapping costs ~1 us per call (booked to the wrapped row); --no-breakdown measures
without wrappers. --profile adds a cProfile run per size aggregated by module (tottime).

Floor (the issue's "bare PyBullet": boxes + cable springs): tools/bench_world.py's loop floor, the
same bodies airborne on taut cables, per physics step one stepSimulation and per body one state
read, one velocity read, one external force and one torque, plus every cable's tension-only
spring-damper in plain Python (CPU time; bench_world.py's docstring has the details).

gym-pybullet-drones (the issue's reference, no dependency of this project): with --gpd-python (or
SWARMLIFT_GPD_PYTHON) naming a Python that has it installed, e.g. a separate venv, each size up to
--gpd-max robots also runs tools/bench_gpd.py under that Python right after swarmlift's flight, for
the same simulated seconds (its PID hover at 500 Hz physics / 50 Hz control, timed the same way),
and the final table gains its real-time factors and swarmlift's ratio to them.
"""
from __future__ import annotations

import argparse
import cProfile
import json
import math
import os
import pstats
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

DEFAULT_SIM_S = {6: 12.0, 10: 12.0, 100: 3.0, 500: 2.0}   # small swarms: past take-off into the lift

TICK_ROWS = ["world (excl. bank)", "bank", "endpoints", "link poll", "link send", "sensors", "perception",
             "controller", "agent (rest)", "recorder"]
START_ROWS = ["start-up: plans", "start-up: swarm", "start-up: agents"]


class Booker:
    """Exclusive wall and CPU accounting of wrapped callables (a wrapped call inside another is
    taken out of its parent)."""

    def __init__(self):
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}
        self._stack: list[list] = []          # [child wall, child cpu]

    def wrap(self, owner, name: str, row: str) -> None:
        fn = owner.__dict__.get(name) if isinstance(owner, type) else getattr(owner, name, None)
        if fn is None:
            return
        pc, pt, stack, wall, cpu = time.perf_counter, time.process_time, self._stack, self.wall, self.cpu
        wall.setdefault(row, 0.0)
        cpu.setdefault(row, 0.0)

        def wrapped(*args, **kw):
            frame = [0.0, 0.0]
            stack.append(frame)
            w0, c0 = pc(), pt()
            try:
                return fn(*args, **kw)
            finally:
                dw, dc = pc() - w0, pt() - c0
                stack.pop()
                wall[row] += dw - frame[0]
                cpu[row] += dc - frame[1]
                if stack:
                    stack[-1][0] += dw
                    stack[-1][1] += dc

        wrapped.__wrapped__ = fn
        setattr(owner, name, wrapped)

    def reset(self) -> None:
        for k in self.wall:
            self.wall[k] = self.cpu[k] = 0.0


def install(booker: Booker) -> None:
    import bench_flight
    import flightstack.agent as agent_mod

    class _Adapter:                          # bench_flight's rows, booked by this Booker
        def wrap(self, owner, name, row):
            booker.wrap(owner, name, row)
    bench_flight.install(_Adapter())
    booker.wrap(agent_mod, "build_plan", "start-up: plans")


def scale_mission(n: int):
    """The mission flown with n robots (see the module docstring)."""
    import numpy as np

    from mission.loader import load_mission, parse_mission
    if n <= 10:
        base = load_mission(ROOT / "mission/campaigns/fig5_base.yaml")
        data = base.model_dump(mode="json", by_alias=True, exclude_unset=True)
        data["robots"]["count"] = n
        data["robots"]["ring_radius_m"] = max(1.2, 1.17 / (2.0 * math.sin(math.pi / n)))
        data["payload"]["mass_kg"] = 0.5 * n
    else:
        base = load_mission(ROOT / "mission/swarm_500.yaml")
        data = base.model_dump(mode="json", by_alias=True, exclude_unset=True)
        data["robots"]["count"] = n
        data["payload"]["mass_kg"] = 1.0 * n
        starts = parse_mission(data).robot_start_positions()
        r_max = float(np.linalg.norm(starts[:, :2], axis=1).max())
        data["robots"]["defaults"]["cable_length_m"] = math.ceil(r_max / 0.75)   # leans <= 0.75 as in swarm_500
    data["name"] = f"scale_{n}"
    return parse_mission(data)


def fly_one(mission, sim_s: float, booker: Booker | None, profile: bool, workers: int | str = 1) -> dict:
    from sim.swarm import SimulatedSwarm
    from swarmlift.fly import fly, memory_link_agent
    hooks = SimpleNamespace(swarm=SimulatedSwarm.lockstep, agent=memory_link_agent)
    if booker is not None:
        booker.wrap(hooks, "swarm", "start-up: swarm")
        booker.wrap(hooks, "agent", "start-up: agents")
        booker.reset()
    built = {}

    def make_swarm(m, seed, *, gui=False):
        sw = hooks.swarm(m, seed, gui=gui)
        built["swarm_wall"], built["swarm_cpu"] = time.perf_counter(), time.process_time()
        return sw

    def make_agent(m, robot, tr):
        ag = hooks.agent(m, robot, tr)
        if robot == m.robot_count:
            built["wall"], built["cpu"] = time.perf_counter(), time.process_time()
        return ag

    prof = cProfile.Profile() if profile else None
    k0 = _children_cpu_s()
    w0, c0 = time.perf_counter(), time.process_time()
    if prof is not None:
        prof.enable()
    summary = fly(mission, out_dir=None, progress=False, duration_s=sim_s, make_swarm=make_swarm,
                  make_agent=make_agent, workers=workers)
    if prof is not None:
        prof.disable()
    w1, c1 = time.perf_counter(), time.process_time()
    if "wall" not in built:        # --workers: the stacks are built in the workers, inside the flight time
        built["wall"], built["cpu"] = built["swarm_wall"], built["swarm_cpu"]
    workers_cpu = _children_cpu_s() - k0      # the stack workers (joined by now)
    out = {"robots": mission.robot_count, "sim_s": float(summary["sim_time_s"]),
           "startup_wall_s": built["wall"] - w0, "startup_cpu_s": built["cpu"] - c0,
           "flight_wall_s": w1 - built["wall"], "flight_cpu_s": c1 - built["cpu"] + workers_cpu,
           "workers_cpu_s": workers_cpu,
           "max_tilt_deg": summary.get("max_tilt_deg"), "collisions": summary.get("collisions"),
           "error": summary.get("error")}
    out["ticks"] = int(round(out["sim_s"] * mission.controller.control_rate_hz)) + 1
    out["rtf_wall"] = out["sim_s"] / max(out["flight_wall_s"], 1e-9)
    out["rtf_cpu"] = out["sim_s"] / max(out["flight_cpu_s"], 1e-9)
    if booker is not None:
        out["rows_wall_s"] = dict(booker.wall)
        out["rows_cpu_s"] = dict(booker.cpu)
    if prof is not None:
        out["profile_by_module"] = by_module(prof)
    return out


def _children_cpu_s() -> float:
    import resource
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def by_module(prof: cProfile.Profile, top: int = 15) -> list[tuple[str, float]]:
    """cProfile tottime summed per source file (project files relative to the repository)."""
    st = pstats.Stats(prof)
    acc: dict[str, float] = {}
    for (file, _line, _fn), (_cc, _nc, tt, _ct, _callers) in st.stats.items():
        if file.startswith(str(ROOT)):
            key = os.path.relpath(file, ROOT)
        elif file.startswith("~") or file.startswith("<"):
            key = "builtins/C (pybullet, numba kernels, numpy)"
        else:
            parts = Path(file).parts
            key = next((parts[i + 1] for i, p in enumerate(parts) if p in ("site-packages", "dist-packages")
                        and i + 1 < len(parts)), Path(file).name)
        acc[key] = acc.get(key, 0.0) + tt
    return sorted(acc.items(), key=lambda kv: -kv[1])[:top]


def floor(n: int, sim_s: float) -> dict:
    """bench_world's loop floor for n robots over sim_s (CPU s per simulated s)."""
    import bench_world
    from mission.loader import parse_mission
    m = parse_mission(bench_world.bench_mission(n))
    steps = max(1, int(round(sim_s * m.physics_rate_hz)))
    rec = bench_world.record(m, n, steps, False)
    cpu = bench_world.run_floor_loop(m, rec["forces"], n)
    return {"steps": steps, "cpu_s": cpu, "rtf_cpu": steps / m.physics_rate_hz / max(cpu, 1e-9)}


def gpd(python: str, n: int, sim_s: float) -> dict:
    """tools/bench_gpd.py for n drones under `python` (a venv with gym-pybullet-drones)."""
    cmd = [python, str(ROOT / "tools/bench_gpd.py"), "--sizes", str(n), "--sim-s", str(sim_s)]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as err:
        return {"error": f"{python}: {err}"}
    if res.returncode != 0:
        tail = (res.stderr.strip().splitlines() or ["no output"])[-1]
        return {"error": f"bench_gpd.py exited {res.returncode}: {tail}"}
    return json.loads(res.stdout.strip().splitlines()[-1])[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 10, 100, 500])
    ap.add_argument("--sim-s", type=float, nargs="+", default=None,
                    help="simulated seconds per size (one value for all, or one per size)")
    ap.add_argument("--floor-s", type=float, default=0.4, help="simulated seconds of the floor per size")
    ap.add_argument("--no-floor", action="store_true")
    ap.add_argument("--no-breakdown", action="store_true", help="no wrappers (honest totals)")
    ap.add_argument("--profile", action="store_true", help="also a cProfile breakdown by module")
    ap.add_argument("--json", default=None)
    ap.add_argument("--workers", default="1", help="fly(workers=...): 1, N or auto; with N > 1 the "
                    "breakdown covers this process only; the CPU figures add the workers' CPU time")
    ap.add_argument("--gpd-python", default=os.environ.get("SWARMLIFT_GPD_PYTHON"),
                    help="a Python with gym-pybullet-drones (default $SWARMLIFT_GPD_PYTHON; none: not run)")
    ap.add_argument("--gpd-max", type=int, default=100, help="largest swarm flown with gym-pybullet-drones")
    args = ap.parse_args(argv)
    from swarmlift.fly_cmd import _workers
    from swarmlift.options import OptionError
    try:
        workers = _workers(args.workers)
    except OptionError as err:
        ap.error(str(err))
    if args.gpd_python and not Path(args.gpd_python).is_file():
        ap.error(f"--gpd-python: no such file: {args.gpd_python}")
    if any(n < 1 for n in args.sizes):
        ap.error(f"--sizes: robot counts must be >= 1, got {args.sizes}")
    if args.sim_s is None:
        sims = [DEFAULT_SIM_S.get(n, 1.0) for n in args.sizes]
    elif len(args.sim_s) == 1:
        sims = args.sim_s * len(args.sizes)
    elif len(args.sim_s) == len(args.sizes):
        sims = list(args.sim_s)
    else:
        ap.error(f"--sim-s: give one value or one per size ({len(args.sizes)}), got {len(args.sim_s)}")
    if any(s <= 0 or not math.isfinite(s) for s in sims):
        ap.error(f"--sim-s: must be > 0, got {sims}")

    booker = None if args.no_breakdown else Booker()
    if booker is not None:
        install(booker)
    t0 = time.process_time()
    from swarmlift.fly import fly
    fly(scale_mission(3), out_dir=None, progress=False, duration_s=0.2)   # imports + numba cache loading
    print(f"imports + numba cache + 0.2 s warm-up flight: {time.process_time() - t0:.1f} s CPU "
          f"({os.cpu_count()} cores)", flush=True)

    results = []
    for n, sim_s in zip(args.sizes, sims):
        load = os.getloadavg()[0]
        m = scale_mission(n)
        r = fly_one(m, sim_s, booker, False, workers)
        r["load_1min"] = load
        if args.profile:
            r["profile_by_module"] = fly_one(m, min(sim_s, 1.0), None, True)["profile_by_module"]
        if not args.no_floor:
            r["floor"] = floor(n, args.floor_s)
        if args.gpd_python and n <= args.gpd_max:
            r["gpd"] = gpd(args.gpd_python, n, sim_s)
            g = r["gpd"]
            print(f"{n} drones, gym-pybullet-drones PID hover: " + (g["error"] if "error" in g else
                  f"{g['rtf_wall']:.3f}x real time wall, {g['rtf_cpu']:.3f}x per CPU s (load {g['load_1min']:.1f})"),
                  flush=True)
        results.append(r)
        fl = f"{r['floor']['rtf_cpu']:6.2f}x" if "floor" in r else "   -"
        print(f"\n{n} robots, {r['sim_s']:.1f} s simulated (load {load:.1f}): full stack {r['rtf_wall']:.3f}x real "
              f"time wall, {r['rtf_cpu']:.3f}x per CPU s; floor {fl} per CPU s; start-up "
              f"{r['startup_wall_s']:.1f} s wall / {r['startup_cpu_s']:.1f} s CPU; max tilt {r['max_tilt_deg']:.1f} deg, "
              f"{r['collisions']} contacts{'; error ' + r['error'] if r['error'] else ''}", flush=True)
        if r["workers_cpu_s"] > 0:
            own = r["flight_cpu_s"] - r["workers_cpu_s"]
            print(f"  CPU s per simulated s: this process {own / r['sim_s']:.3f}, stack workers "
                  f"{r['workers_cpu_s'] / r['sim_s']:.3f} (their build included)", flush=True)
        if booker is not None:
            ticks = r["ticks"]
            tot_w = r["flight_wall_s"]
            print(f"  {'part':22s} {'ms/tick wall':>12s} {'ms/tick CPU':>12s} {'share':>6s}")
            cov_w = cov_c = 0.0
            for k in TICK_ROWS:
                w, c = r["rows_wall_s"].get(k, 0.0), r["rows_cpu_s"].get(k, 0.0)
                cov_w, cov_c = cov_w + w, cov_c + c
                print(f"  {k:22s} {1e3 * w / ticks:12.3f} {1e3 * c / ticks:12.3f} {100 * w / max(tot_w, 1e-9):5.1f}%")
            ow, oc = tot_w - cov_w, r["flight_cpu_s"] - cov_c
            print(f"  {'other (fly.py loop)':22s} {1e3 * ow / ticks:12.3f} {1e3 * oc / ticks:12.3f} "
                  f"{100 * ow / max(tot_w, 1e-9):5.1f}%")
            print(f"  {'start-up part':22s} {'s wall':>12s} {'s CPU':>12s}")
            for k in START_ROWS:
                print(f"  {k:22s} {r['rows_wall_s'].get(k, 0.0):12.2f} {r['rows_cpu_s'].get(k, 0.0):12.2f}")
        if "profile_by_module" in r:
            print("  cProfile tottime by module (s):")
            for mod, tt in r["profile_by_module"]:
                print(f"    {tt:8.2f}  {mod}")

    print(f"\n{'robots':>6} {'sim s':>6} {'RTF wall':>9} {'RTF CPU':>8} {'floor RTF CPU':>14} {'gpd wall':>9} "
          f"{'gpd CPU':>8} {'x gpd wall':>10} {'x gpd CPU':>9} {'start-up s':>11} {'load':>5}")
    for r in results:
        fl = f"{r['floor']['rtf_cpu']:14.2f}" if "floor" in r else f"{'-':>14s}"
        g = r.get("gpd", {})
        gp = (f"{g['rtf_wall']:>9.3f} {g['rtf_cpu']:>8.3f} {r['rtf_wall'] / g['rtf_wall']:>10.2f} "
              f"{r['rtf_cpu'] / g['rtf_cpu']:>9.2f}" if "rtf_wall" in g else f"{'-':>9} {'-':>8} {'-':>10} {'-':>9}")
        print(f"{r['robots']:>6} {r['sim_s']:>6.1f} {r['rtf_wall']:>9.3f} {r['rtf_cpu']:>8.3f} {fl} {gp} "
              f"{r['startup_wall_s']:>11.1f} {r['load_1min']:>5.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=repr))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
