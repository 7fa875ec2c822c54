"""CPU cost of whole lockstep Fig. 5 flights (10 robots, 30 s simulated), by component.

    PYTHONPATH=. python tools/bench_flight.py [--flights 3] [--first 0] [--grid mission/campaigns/fig5_quick.yaml]
                                              [--no-breakdown] [--json out.json] [--workers N|auto]

Flies the first --flights runs of the grid (after skipping --first) exactly as a campaign worker
does (`swarmlift.fly.fly(build_mission(spec), out_dir=None, seed=spec.seed, ...)`) and prints CPU
seconds (time.process_time: the machine is shared) per flight and per simulated second, the
start-up a worker pays once (imports, numba cache loading, a 0.2 s warm-up flight, not counted),
and a breakdown by component. The breakdown wraps the components' entry points in process_time
wrappers that book *exclusive* time (a wrapped call inside another wrapped call is taken out of
its parent), so the rows add up to the flight total; "other" is what no wrapper covers (fly.py's
loop, events, summary). Wrapping costs ~1 us per call, booked to the wrapped row; --no-breakdown
measures the flights without wrappers (the honest total).

Rows:
  world (excl. bank)   sim.world.World.step minus the autopilot bank
  bank                 sim.autopilot.bank.AutopilotBank.update (inside World.step)
  endpoints            sim.mavlink.endpoint.VehicleEndpoint.update
  link poll / send     flightstack.link.pymavlink_link.PymavlinkLink.poll / send_setpoint (+ commands)
  perception           flightstack.perception.facade.Perception.update
  sensors              sim.sensors.suite.SensorSuite.sample (+ bank estimates for de-rotation)
  controller           outer loops' compute() and the reference generator's sample()
  agent (rest)         flightstack.agent.Agent.step / on_sensors minus the rows above
  recorder             FlightRecorder.record (or its halves record_truth / record_status) / observe_tilt
                       + swarmlift.fly.status_telemetry
  other                flight total minus all rows
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

T_START = time.process_time()
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


class _Booker:
    """Exclusive process-time accounting for wrapped functions."""

    def __init__(self):
        self.excl: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._stack: list[list] = []      # [row, child time]

    def wrap(self, owner, name: str, row: str) -> None:
        fn = owner.__dict__.get(name)
        if fn is None:
            return
        clock, stack, excl, calls = time.process_time, self._stack, self.excl, self.calls
        excl.setdefault(row, 0.0)
        calls.setdefault(row, 0)

        def wrapped(*args, **kw):
            frame = [row, 0.0]
            stack.append(frame)
            t0 = clock()
            try:
                return fn(*args, **kw)
            finally:
                dt = clock() - t0
                stack.pop()
                excl[row] += dt - frame[1]
                calls[row] += 1
                if stack:
                    stack[-1][1] += dt

        wrapped.__wrapped__ = fn
        setattr(owner, name, wrapped)

    def wrap_module_fn(self, module, name: str, row: str) -> None:
        self.wrap(module, name, row)

    def reset(self) -> None:
        for k in self.excl:
            self.excl[k] = 0.0
            self.calls[k] = 0


def install(booker: _Booker) -> None:
    import flightstack.agent as agent_mod
    import flightstack.control.baselines as baselines
    import flightstack.control.dissipative as dissipative
    import flightstack.control.reference as reference
    import flightstack.link.pymavlink_link as pl
    import flightstack.perception.facade as facade
    import sim.autopilot.bank as bank
    import sim.mavlink.endpoint as endpoint
    import sim.sensors.suite as suite
    import sim.swarm as swarm_mod
    import sim.world as world
    import swarmlift.fly as fly_mod
    import swarmlift.report.recorder as recorder

    booker.wrap(world.World, "step", "world (excl. bank)")
    booker.wrap(bank.AutopilotBank, "update", "bank")
    booker.wrap(bank.AutopilotBank, "estimate", "sensors")
    booker.wrap(bank.AutopilotBank, "estimates", "sensors")
    booker.wrap(endpoint.VehicleEndpoint, "update", "endpoints")
    booker.wrap(swarm_mod, "update_endpoints", "endpoints")       # a swarm's endpoints, together
    booker.wrap(pl.PymavlinkLink, "poll", "link poll")
    for name in ("send_setpoint", "command_arm", "command_takeoff", "command_land", "command_hold",
                 "command_offboard", "command_gripper"):
        booker.wrap(pl.PymavlinkLink, name, "link send")
    booker.wrap(facade.Perception, "update", "perception")
    booker.wrap(suite.SensorSuite, "sample", "sensors")
    for mod in (dissipative, baselines):
        for obj in vars(mod).values():
            if isinstance(obj, type) and "compute" in obj.__dict__ and obj.__module__ == mod.__name__:
                booker.wrap(obj, "compute", "controller")
    for obj in vars(reference).values():
        if isinstance(obj, type) and "sample" in obj.__dict__ and obj.__module__ == reference.__name__:
            booker.wrap(obj, "sample", "controller")
    booker.wrap(agent_mod.Agent, "step", "agent (rest)")
    booker.wrap(agent_mod.Agent, "on_sensors", "agent (rest)")
    booker.wrap(recorder.FlightRecorder, "record", "recorder")
    booker.wrap(recorder.FlightRecorder, "record_truth", "recorder")     # a late sample's two halves
    booker.wrap(recorder.FlightRecorder, "record_status", "recorder")
    booker.wrap(recorder.FlightRecorder, "observe_tilt", "recorder")
    booker.wrap(fly_mod, "status_telemetry", "recorder")


ORDER = ["world (excl. bank)", "bank", "endpoints", "link poll", "link send", "perception", "sensors",
         "controller", "agent (rest)", "recorder"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="mission/campaigns/fig5_quick.yaml")
    ap.add_argument("--flights", type=int, default=3)
    ap.add_argument("--first", type=int, default=0, help="skip this many runs of the grid")
    ap.add_argument("--no-breakdown", action="store_true", help="no wrappers (honest totals)")
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    ap.add_argument("--workers", default="1", help="fly(workers=...): 1 (in-process), N or auto (the CPU "
                    "figures then count this process only)")
    ap.add_argument("--summaries", default=None,
                    help="write the flights' summary dicts (wall_time_s dropped) to this JSON file (bit-identity checks)")
    args = ap.parse_args()
    from swarmlift.fly_cmd import _workers
    from swarmlift.options import OptionError
    try:
        workers = _workers(args.workers)
    except OptionError as err:
        ap.error(str(err))

    from swarmlift.campaign.grid import build_mission, expand, load_grid
    from swarmlift.fly import fly
    booker = _Booker()
    if not args.no_breakdown:
        install(booker)
    specs = expand(load_grid(args.grid))[args.first:args.first + args.flights]
    # start-up as a campaign worker pays it once: imports, numba cache loading, first calls
    # (a 0.2 s flight of the first run, not counted below)
    fly(build_mission(specs[0]), out_dir=None, seed=specs[0].seed, progress=False, duration_s=0.2)
    t_import = time.process_time() - T_START

    rows, flights, summaries = {k: 0.0 for k in ORDER}, [], {}
    for spec in specs:
        mission = build_mission(spec)
        booker.reset()
        c0 = time.process_time()
        summary = fly(mission, out_dir=None, seed=spec.seed, progress=False, duration_s=spec.duration_s,
                      workers=workers)
        cpu = time.process_time() - c0
        summaries[spec.key] = {k: v for k, v in summary.items() if k != "wall_time_s"}
        sim_s = float(summary.get("sim_time_s", spec.duration_s))
        flights.append({"run": spec.key, "seed": spec.seed,
                        "cpu_s": cpu, "sim_s": sim_s})
        for k in ORDER:
            rows[k] += booker.excl.get(k, 0.0)
        print(f"flight {len(flights)}/{len(specs)} seed {spec.seed}: {cpu:6.2f} s CPU, {sim_s:5.1f} s simulated, "
              f"{cpu / max(sim_s, 1e-9):.3f} s CPU per sim s", flush=True)

    total = sum(f["cpu_s"] for f in flights)
    sim_total = sum(f["sim_s"] for f in flights)
    nf = max(1, len(flights))
    print(f"\nstart-up (imports, numba cache loading, a 0.2 s warm-up flight): {t_import:.2f} s CPU")
    print(f"per flight: {total / nf:.2f} s CPU ({total / max(sim_total, 1e-9):.3f} s CPU per simulated s)")
    if not args.no_breakdown:
        print("\nbreakdown (exclusive CPU s per flight, share of flight total):")
        covered = 0.0
        for k in ORDER:
            v = rows[k] / nf
            covered += v
            print(f"  {k:20s} {v:6.2f} s  {100 * v / max(total / nf, 1e-9):5.1f} %")
        other = total / nf - covered
        print(f"  {'other':20s} {other:6.2f} s  {100 * other / max(total / nf, 1e-9):5.1f} %")
    per_flight = total / nf
    print(f"\nprojected 360-flight campaign on 2 workers (each pays the start-up once): "
          f"360 x {per_flight:.2f} / 2 + {t_import:.2f} = {(360 * per_flight / 2 + t_import) / 60:.1f} min CPU per worker")
    if args.json:
        Path(args.json).write_text(json.dumps({"startup_s": t_import, "flights": flights,
                                               "rows_per_flight": {k: rows[k] / nf for k in ORDER}}, indent=2))
    if args.summaries:
        Path(args.summaries).write_text(json.dumps(summaries, indent=1, sort_keys=True, default=repr))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
