"""Where each process's time goes per control tick in a `fly(..., workers=W)` flight, and how long
each side waits for the other at the tick barrier.

    PYTHONPATH=. python tools/probe_workers.py [--sizes 6 10 100] [--sim-s 6 6 1.5] [--workers 2]
                                               [--from-s 0] [--mission FILE] [--json out.json]

--from-s T: fly T simulated seconds unbooked first and book only the --sim-s after them (the take-off
seconds are not the flight: at 500 robots the first ~3.5 s are 500 robots standing on the ground).
--mission FILE: fly that mission (its own robot count) instead of bench_scale's mission per size.

Wrappers installed from outside before the flight (nothing in production code is timed); they
book exclusive wall (perf_counter) and CPU (process_time) time per row, as tools/bench_scale.py's
Booker does (a wrapped call inside another is taken out of its parent). The workers are forked
with the wrappers in place; each books into its own copy and hands its rows back in a file when
its loop ends. Rows:

this process   bench_flight's rows (world excl. bank, bank, endpoints, sensors, recorder) plus
               begin_tick (rest)     begin_tick's own loop; split out of it: events (MissionEvents.update),
                                     link gates (LinkGate.pump), truth snapshot (World.state, every caller)
               world: split out of world (excl. bank): compiled runs (bullet_direct.run_kernel: the physics
                                     steps between two autopilot ticks in one call, forces + force command +
                                     simulation step + reads), and where steps go one by one (no direct path,
                                     held robots, scripted forces, a snap) stepSimulation, reads (one position
                                     + one velocity call per body), forces kernel, force calls (one force + one
                                     torque call per body: _apply_forces minus its kernel); contact counter
               hand-over: start      reading every pipe, building the per-worker message
               hand-over: pickle     the message pickled (stacks._put, or Connection.send, minus the write)
               hand-over: pipe write / pipe read   the OS pipe, both ways
               hand-over: unpickle   stacks._take (or Connection.recv) minus the read
               hand-over: writes     the returned chunks put on the robots' pipes (write_at)
               barrier wait          Connection.poll: waiting for a worker's reply
               other                 the flight's wall / CPU minus every row (fly.py's loop)
a worker       stacks                Agent.on_sensors + Agent.step (every row inside it included)
               sensors               SensorSuite.sample (the frames, sampled in the workers since h/vehicle)
               unpickle / pickle / pipe write   as above
               wait                  Connection._recv_bytes: waiting for the next message and reading it
               other                 the serve loop's rest (taps, dicts)

Per tick = row / control ticks flown. The wrappers cost ~1 us per call (booked to the row).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

WORLD_ROWS = ["world: compiled runs", "world: stepSimulation", "world: reads", "world: forces kernel",
              "world: force calls", "world: contact counter"]
PARENT_ROWS = ["world (excl. bank)"] + WORLD_ROWS + ["bank", "endpoints", "sensors", "events", "link gates",
               "truth snapshot", "begin_tick (rest)", "hand-over: start",
               "hand-over: pickle", "hand-over: pipe write", "barrier wait", "hand-over: pipe read",
               "hand-over: unpickle", "hand-over: writes", "recorder"]
STACK_ROWS = ["link poll", "link send", "perception", "controller", "agent (rest)"]
WORKER_ROWS = ["stacks", "sensors", "wait", "unpickle", "pickle", "pipe write"]


def install(booker, out_dir: Path) -> None:
    import multiprocessing.connection as mpc

    import bench_scale
    import sim.swarm as swarm_mod
    import swarmlift.stacks as stacks_mod
    import pybullet
    import sim.bodies as bodies_mod
    import sim.swarm_events as events_mod
    import sim.world as world_mod
    bench_scale.install(booker)
    booker.wrap(swarm_mod.SimulatedSwarm, "begin_tick", "begin_tick (rest)")
    booker.wrap(events_mod.MissionEvents, "update", "events")
    booker.wrap(events_mod.LinkGate, "pump", "link gates")
    booker.wrap(world_mod.World, "state", "truth snapshot")
    booker.wrap(world_mod, "run_kernel", "world: compiled runs")
    booker.wrap(pybullet, "stepSimulation", "world: stepSimulation")
    booker.wrap(world_mod.World, "_read", "world: reads")
    booker.wrap(world_mod, "forces_kernel", "world: forces kernel")
    booker.wrap(world_mod.World, "_apply_forces", "world: force calls")
    booker.wrap(bodies_mod.CollisionCounter, "check", "world: contact counter")
    booker.wrap(stacks_mod.WorkerStacks, "start", "hand-over: start")
    booker.wrap(stacks_mod.WorkerStacks, "_write", "hand-over: writes")
    booker.wrap(mpc._ConnectionBase, "send", "hand-over: pickle")      # before commit 1b71611
    booker.wrap(mpc._ConnectionBase, "recv", "hand-over: unpickle")
    booker.wrap(stacks_mod, "_put", "hand-over: pickle")                # since
    booker.wrap(stacks_mod, "_take", "hand-over: unpickle")
    booker.wrap(mpc._ConnectionBase, "poll", "barrier wait")
    booker.wrap(mpc.Connection, "_send_bytes", "hand-over: pipe write")
    booker.wrap(mpc.Connection, "_recv_bytes", "hand-over: pipe read")

    serve = stacks_mod._worker_main
    import flightstack.agent as agent_mod
    agent_step = agent_mod.Agent.step          # booked ("agent (rest)")
    window = {}                                # the worker's mark at the first step at or after FROM_S

    def step(self, now_s):                     # outermost: no booked call is open here
        if "wall" not in window and now_s >= FROM_S - 1e-9:
            window.update(wall=time.perf_counter(), cpu=time.process_time(), rows_wall=dict(booker.wall),
                          rows_cpu=dict(booker.cpu))
        return agent_step(self, now_s)
    agent_mod.Agent.step = step

    def worker_main(*args, **kw):            # runs in the forked worker: its own copy of the booker
        booker.reset()
        booker._stack.clear()
        window.clear()
        w0, c0 = time.perf_counter(), time.process_time()
        try:
            return serve(*args, **kw)
        finally:
            w1, c1 = time.perf_counter(), time.process_time()
            if FROM_S > 0 and "wall" in window:      # only the window: rows minus their values at its start
                rows = {"wall_s": w1 - window["wall"], "cpu_s": c1 - window["cpu"],
                        "rows_wall_s": {k: v - window["rows_wall"].get(k, 0.0) for k, v in booker.wall.items()},
                        "rows_cpu_s": {k: v - window["rows_cpu"].get(k, 0.0) for k, v in booker.cpu.items()}}
            else:
                rows = {"wall_s": w1 - w0, "cpu_s": c1 - c0,
                        "rows_wall_s": dict(booker.wall), "rows_cpu_s": dict(booker.cpu)}
            (out_dir / f"worker-{os.getpid()}.json").write_text(json.dumps(rows))
    stacks_mod._worker_main = worker_main


def _worker_rows(w: dict) -> dict:
    """A worker's rows renamed (the parent's names mean the worker's own parts there)."""
    rename = {"hand-over: pickle": "pickle", "hand-over: unpickle": "unpickle", "hand-over: pipe write": "pipe write",
              "hand-over: pipe read": "wait"}
    out = {"wall": {}, "cpu": {}}
    for key, src in (("wall", "rows_wall_s"), ("cpu", "rows_cpu_s")):
        rows = w[src]
        out[key]["stacks"] = sum(rows.get(k, 0.0) for k in STACK_ROWS)
        out[key]["sensors"] = rows.get("sensors", 0.0)     # SensorSuite.sample, since the workers sample
        for k, v in rename.items():
            out[key][v] = out[key].get(v, 0.0) + rows.get(k, 0.0)
        out[key]["build"] = rows.get("start-up: agents", 0.0)     # make_agent (its plans inside)
        covered = sum(out[key].values())
        out[key]["other"] = w[key + "_s"] - covered
    return out


def probe(n: int, sim_s: float, workers, out_dir: Path, mission_file: str | None = None) -> dict:
    import bench_scale
    from swarmlift.fly import fly, memory_link_agent
    from sim.swarm import SimulatedSwarm
    booker = PROBE_BOOKER
    for f in out_dir.glob("worker-*.json"):
        f.unlink()
    if mission_file is None:
        m = bench_scale.scale_mission(n)
    else:
        from mission.loader import load_mission
        m = load_mission(mission_file)
        n = m.robot_count
    mark = {}
    begin = SimulatedSwarm.begin_tick          # booked ("begin_tick (rest)")

    def begin_tick(self, *a, **kw):            # outermost: no booked call is open here
        if FROM_S > 0 and "window" not in mark and self.world.t_s >= FROM_S - 1e-9:
            mark.update(window=True, wall=time.perf_counter(), cpu=time.process_time(),
                        rows_wall=dict(booker.wall), rows_cpu=dict(booker.cpu))
        return begin(self, *a, **kw)
    SimulatedSwarm.begin_tick = begin_tick

    def make_swarm(mm, seed, *, gui=False):
        sw = SimulatedSwarm.lockstep(mm, seed, gui=gui)
        return sw

    def make_agent(mm, robot, tr):
        w0, c0 = time.perf_counter(), time.process_time()
        ag = memory_link_agent(mm, robot, tr)
        booker.wall["start-up: agents"] = booker.wall.get("start-up: agents", 0.0) + time.perf_counter() - w0
        booker.cpu["start-up: agents"] = booker.cpu.get("start-up: agents", 0.0) + time.process_time() - c0
        return ag

    import swarmlift.stacks as stacks_mod
    init = stacks_mod.WorkerStacks.__init__

    def ws_init(self, *a, **kw):              # the flight starts once the workers' stacks are built
        init(self, *a, **kw)
        booker.reset()
        mark["wall"], mark["cpu"] = time.perf_counter(), time.process_time()
    stacks_mod.WorkerStacks.__init__ = ws_init
    local_init = stacks_mod.LocalStacks.__init__
    try:
        load = os.getloadavg()[0]
        booker.reset()
        w0, c0 = time.perf_counter(), time.process_time()
        s = fly(m, out_dir=None, progress=False, duration_s=FROM_S + sim_s, make_swarm=make_swarm,
                make_agent=make_agent, workers=workers)
        w1, c1 = time.perf_counter(), time.process_time()
    finally:
        stacks_mod.WorkerStacks.__init__ = init
        stacks_mod.LocalStacks.__init__ = local_init
        SimulatedSwarm.begin_tick = begin
    if "window" in mark:                      # only the window: every row minus its value at the start
        for k in booker.wall:
            booker.wall[k] -= mark["rows_wall"].get(k, 0.0)
            booker.cpu[k] -= mark["rows_cpu"].get(k, 0.0)
    if "wall" not in mark:                    # in-process: the agents' build is booked as its row
        mark["wall"] = w0 + booker.wall.get("start-up: agents", 0.0)
        mark["cpu"] = c0 + booker.cpu.get("start-up: agents", 0.0)
    window_s = float(s["sim_time_s"]) - FROM_S
    ticks = int(round(window_s * m.controller.control_rate_hz)) + (1 if FROM_S <= 0 else 0)
    flight_w, flight_c = w1 - mark["wall"], c1 - mark["cpu"]
    rows_w = {k: v for k, v in booker.wall.items() if not k.startswith("start-up")}
    rows_c = {k: v for k, v in booker.cpu.items() if not k.startswith("start-up")}
    rows_w["other"] = flight_w - sum(rows_w.values())
    rows_c["other"] = flight_c - sum(rows_c.values())
    workers_out = [_worker_rows(json.loads(f.read_text())) | {"raw": json.loads(f.read_text())}
                   for f in sorted(out_dir.glob("worker-*.json"))]
    return {"robots": n, "sim_s": window_s, "from_s": FROM_S, "ticks": ticks, "load_1min": load,
            "mission": m.name,
            "workers": workers, "flight_wall_s": flight_w, "flight_cpu_s": flight_c,
            "parent_wall": rows_w, "parent_cpu": rows_c, "workers_rows": workers_out,
            "error": s.get("error")}


def show(r: dict) -> None:
    t = r["ticks"]
    ms = lambda v: 1e3 * v / t  # noqa: E731
    print(f"\n{r['robots']} robots ({r['mission']}), {r['sim_s']:.2f} s from {r['from_s']:.1f} s, W={r['workers']}, "
          f"load {r['load_1min']:.1f}: "
          f"{ms(r['flight_wall_s']):.3f} ms wall / {ms(r['flight_cpu_s']):.3f} ms CPU per tick (this process)"
          f"{'; error ' + r['error'] if r['error'] else ''}")
    print(f"  {'this process':24s} {'wall ms':>9s} {'CPU ms':>9s}")
    keys = [k for k in PARENT_ROWS + STACK_ROWS + ["other"] if k in r["parent_wall"]]
    for k in keys:
        w, c = r["parent_wall"][k], r["parent_cpu"][k]
        if abs(w) > 1e-6 or abs(c) > 1e-6:
            print(f"  {k:24s} {ms(w):9.3f} {ms(c):9.3f}")
    if r["workers_rows"]:
        pc, pw = r["parent_cpu"], r["parent_wall"]
        physics = ms(sum(pc.get(k, 0.0) for k in ["world (excl. bank)", "bank"] + WORLD_ROWS))
        # the frames a worker samples ahead fall in this process's events and endpoints, not in the physics
        busy = [ms(wr["raw"]["cpu_s"] - wr["cpu"]["build"] - wr["cpu"]["sensors"]) for wr in r["workers_rows"]]
        waits = [ms(wr["wall"]["wait"]) for wr in r["workers_rows"]]
        print(f"  critical path (CPU per tick): this process {ms(r['flight_cpu_s']):.3f} (physics {physics:.3f}, the rest "
              f"{ms(r['flight_cpu_s']) - physics:.3f}), busiest worker {max(busy):.3f} (its sampling ahead not counted); in the overlapped window the "
              f"{'physics' if physics >= max(busy) else 'worker'} is the longer; waits (wall): this process "
              f"{ms(pw.get('barrier wait', 0.0)):.3f} at the barrier, workers {', '.join(f'{x:.3f}' for x in waits)}")
    for i, wr in enumerate(r["workers_rows"]):
        print(f"  {'worker ' + str(i + 1):24s} {'wall ms':>9s} {'CPU ms':>9s}   (loop {ms(wr['raw']['wall_s']):.3f} wall, "
              f"{ms(wr['raw']['cpu_s']):.3f} CPU per tick incl. build)")
        for k in WORKER_ROWS + ["other", "build"]:
            print(f"    {k:22s} {ms(wr['wall'][k]):9.3f} {ms(wr['cpu'][k]):9.3f}")


PROBE_BOOKER = None
FROM_S = 0.0


def main(argv=None) -> int:
    global PROBE_BOOKER, FROM_S
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 10, 100])
    ap.add_argument("--sim-s", type=float, nargs="+", default=[6.0, 6.0, 1.5])
    ap.add_argument("--workers", default="2")
    ap.add_argument("--json", default=None)
    ap.add_argument("--from-s", type=float, default=0.0, help="simulated s flown before the booked window")
    ap.add_argument("--mission", default=None, help="fly this mission file (its robot count; --sizes ignored)")
    ap.add_argument("--tmp", default=None, help="folder for the workers' row files (default: a fresh temp dir)")
    args = ap.parse_args(argv)
    import tempfile

    import bench_scale
    sims = args.sim_s * len(args.sizes) if len(args.sim_s) == 1 else args.sim_s
    workers = "auto" if args.workers == "auto" else int(args.workers)
    out_dir = Path(args.tmp or tempfile.mkdtemp(prefix="probe_workers-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    from swarmlift.fly import fly
    fly(bench_scale.scale_mission(3), out_dir=None, progress=False, duration_s=0.2)   # imports, numba cache
    PROBE_BOOKER = bench_scale.Booker()
    install(PROBE_BOOKER, out_dir)
    FROM_S = args.from_s
    res = []
    for n, s in zip(args.sizes if args.mission is None else [0], sims):
        r = probe(n, s, workers, out_dir, args.mission)
        show(r)
        res.append(r)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
