"""Lockstep flight: the World, one PX4-compatible MAVLink endpoint per robot on a memory pipe,
one flight stack (link + Agent) per robot on the other end, each fed its own sensor frames, all
stepped on simulated time, with mission events, a flight recorder and the flight report.

Per control tick (controller.control_rate_hz, 50 Hz by default):
    events -> endpoints.update(t) -> sensors.sample -> agents.on_sensors / agents.step(t)
    -> recorder (at report.rate_hz) -> world.step(physics steps per tick)
The autopilot runs inside world.step at its own rate. Nothing reads the wall clock except the
progress bar and `wall_time_s`, so one seed gives one flight.
"""
from __future__ import annotations

import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from mission.schema import Mission
from swarmlift.events import EventScheduler, LinkGate
from swarmlift.report.recorder import FlightRecorder, RobotTelemetry
from swarmlift.report.summary import summarize

DONE_PHASES = {"done", "finished", "landed", "complete", "completed"}
DONE_HOLD_S = 2.0     # stop early once every stack has reported done for this long
MAX_ROBOTS_STACK_EVENTS = 20   # summary.json lists the stacks' own phase changes up to this swarm size


class PartMissing(RuntimeError):
    """A part of the system this build does not have (message names it)."""


@dataclass
class Parts:
    """Factories for the pieces a flight is built from (tests inject fakes)."""
    world: Callable[..., Any]                 # (mission, seed, gui) -> World
    transport_pair: Callable[[], tuple]       # () -> (vehicle end, companion end)
    endpoint: Callable[..., Any]              # (index, bank, transport, home, gripper) -> VehicleEndpoint
    link: Callable[..., Any]                  # (url, sysid, transport) -> AutopilotLink
    agent: Callable[..., Any]                 # (mission, robot 1-based, link) -> Agent
    sensors: Optional[Callable[..., Any]]     # (mission, rng) -> SensorSuite, or None


def default_parts() -> Parts:
    """The real parts; raises PartMissing naming whatever is not there."""
    missing, got = [], {}

    def need(key, module, attr):
        import importlib
        try:
            got[key] = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as err:
            missing.append(f"{module}.{attr} ({err})")

    need("world", "sim.world", "World")
    need("transport", "protocol.transport", "MemoryTransport")
    need("endpoint", "sim.mavlink.endpoint", "VehicleEndpoint")
    need("open_link", "flightstack.link", "open_link")
    need("agent", "flightstack.agent", "Agent")
    try:
        from sim.sensors import SensorSuite
    except ImportError:
        SensorSuite = None
    if missing:
        raise PartMissing("cannot fly, missing: " + "; ".join(missing))
    open_link = got["open_link"]
    return Parts(
        world=lambda m, seed, gui: got["world"](m, seed=seed, gui=gui),
        transport_pair=got["transport"].pair,
        endpoint=lambda i, bank, tr, home, grip: got["endpoint"](i, bank, tr, home, grip, sysid=mavlink_sysid(i + 1)),
        link=lambda url, robot, tr: open_link("memory://", mavlink_sysid(robot), transport=tr),
        agent=got["agent"],
        sensors=SensorSuite,
    )


def mavlink_sysid(robot: int) -> int:
    """MAVLink system id of robot k: k for k <= 255; wrapped beyond (lockstep pipes are point to
    point, so larger swarms only need ids unique per link)."""
    return (int(robot) - 1) % 255 + 1


@dataclass
class FlightContext:
    """What events act on."""
    world: Any
    agents: list
    gates: list
    perception_off: list
    endpoints: list = field(default_factory=list)


def _vec(obj, *names) -> np.ndarray:
    for name in names:
        v = getattr(obj, name, None) if obj is not None else None
        if v is not None:
            a = np.asarray(v, dtype=float).reshape(-1)
            if a.size == 3:
                return a
    return np.full(3, np.nan)


def agent_telemetry(agents: list) -> RobotTelemetry:
    """Batch what every agent's `status` reports (NaN / "" where it reports nothing)."""
    n = len(agents)
    ref, node, pref = np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    mode = [""] * n
    for i, ag in enumerate(agents):
        st = getattr(ag, "status", None)
        if st is None:
            continue
        ref[i] = _vec(st, "position_ref_m", "ref_m", "reference_m", "setpoint_m")
        node[i] = _vec(st, "virtual_node_m", "node_m")
        pref[i] = _vec(st, "payload_ref_m")
        r = getattr(st, "reference", None)
        if not np.isfinite(pref[i]).all() and r is not None:
            pref[i] = _vec(r, "payload_ref_m")
        phase = getattr(st, "phase", getattr(st, "mode", ""))
        mode[i] = str(getattr(phase, "name", phase)).lower()
    return RobotTelemetry(ref, node, pref, mode)


def _all_done(tel: RobotTelemetry) -> bool:
    return bool(tel.mode) and all(m in DONE_PHASES for m in tel.mode)


class _Outputs:
    """Writes into a hidden sibling directory and renames it to `out_dir` at the end, so an
    output directory is either complete or absent."""

    def __init__(self, out_dir: Path):
        self.final = Path(out_dir)
        if self.final.exists() and any(self.final.iterdir()):
            raise FileExistsError(f"{self.final}: output directory exists and is not empty")
        self.final.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.final.parent / f".{self.final.name}.partial-{os.getpid()}"
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.tmp.mkdir()

    def commit(self) -> Path:
        if self.final.exists():
            self.final.rmdir()      # empty (checked above)
        os.replace(self.tmp, self.final)
        return self.final

    def abandon(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


def fly(mission: Mission, out_dir: Path | None = None, seed: int | None = None, *,
        progress: bool = False, duration_s: float | None = None, gui: bool = False, live: bool = False,
        parts: Parts | None = None, stop_when_done: bool = True) -> dict:
    """Fly `mission` in lockstep; returns the summary.json dict. With `out_dir`, also writes
    summary.json, timeseries.csv, telemetry.rrd and the PNG plots there (atomically).
    Ctrl-C ends the flight early: the outputs are still written, with `interrupted: true`."""
    seed = mission.seed if seed is None else int(seed)
    duration = float(duration_s if duration_s is not None else mission.duration_s)
    parts = parts or default_parts()
    out = _Outputs(out_dir) if out_dir is not None else None
    rrd = None
    world = None
    try:
        if out is not None and mission.report.rrd or live:
            from swarmlift.report.rrd import RrdLogger
            rrd = RrdLogger(mission, out.tmp / "telemetry.rrd" if (out and mission.report.rrd) else None, live=live)
        result = _run(mission, seed, duration, parts, rrd, progress, gui, stop_when_done)
        world = result.pop("_world")
        data = result.pop("_data")
        summary = result["summary"]
        if rrd is not None:
            rrd.close(data)
            rrd = None
        if out is not None:
            _write_outputs(out.tmp, mission, data, summary)
            summary["out_dir"] = str(out.commit())
            out = None
        return summary
    finally:
        if rrd is not None:
            rrd.close(None)
        if out is not None:
            out.abandon()
        if world is not None:
            world.close()


def _write_outputs(d: Path, mission: Mission, data, summary: dict) -> None:
    import json

    from swarmlift.report.csv_writer import write_timeseries_csv
    write_timeseries_csv(d / "timeseries.csv", data)
    if mission.report.plots:
        from swarmlift.report.plots import write_plots
        write_plots(d, data, mission.name, summary.get("events"), mission.world.platforms)
    (d / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    (d / "mission.json").write_text(mission.model_dump_json(indent=2, by_alias=True) + "\n")


def _run(mission: Mission, seed: int, duration: float, parts: Parts, rrd, progress: bool, gui: bool,
         stop_when_done: bool) -> dict:
    wall0 = time.perf_counter()
    n = mission.robot_count
    world = parts.world(mission, seed, gui)
    sched = EventScheduler(list(mission.events))
    try:
        bank = world.autopilot

        def gripper(i: int, release: bool) -> None:
            if release:
                world.release_cable(i)
                sched.note(world.t_s, "gripper_open", i + 1, by="MAVLink")
            else:     # the hook closes; the cable is on only if it reaches the payload
                hooked = world.attach_cable(i) is not False
                sched.note(world.t_s, "gripper_close", i + 1, by="MAVLink", hooked=hooked)

        endpoints, gates, agents = [], [], []
        for i in range(n):
            vehicle_end, companion_end = parts.transport_pair()
            endpoints.append(parts.endpoint(i, bank, vehicle_end, mission.home, gripper))
            gates.append(LinkGate(companion_end))
            link = parts.link(mission.robot(i + 1).link, i + 1, gates[i])
            agents.append(parts.agent(mission, i + 1, link))
        rngs = np.random.SeedSequence(seed).spawn(3)
        suite = parts.sensors(mission, np.random.default_rng(rngs[2])) if parts.sensors else None
        if suite is not None and mission.sensors.mode == "raycast" and hasattr(suite, "attach_bullet"):
            suite.attach_bullet(world.client, world.robot_ids)
        ctx = FlightContext(world, agents, gates, [False] * n, endpoints)
        ctrl_hz = mission.controller.control_rate_hz
        # record every k-th control tick (evenly spaced samples at or below report.rate_hz)
        recorder = FlightRecorder(n, ctrl_hz / max(1, math.ceil(ctrl_hz / mission.report.rate_hz - 1e-9)))
        steps_per_tick = max(1, int(round(mission.physics_rate_hz / ctrl_hz)))
        sensor_hz = mission.sensors.rate_hz or float(getattr(suite, "rate_hz", ctrl_hz) or ctrl_hz)
        sensor_every = max(1, int(round(ctrl_hz / sensor_hz)))
        n_ticks = int(math.ceil(duration * mission.physics_rate_hz / steps_per_tick - 1e-9))
        bar = _progress(duration, mission.name) if progress else None
        interrupted, error, done_since, tick = False, None, None, 0
        try:
            for tick in range(n_ticks + 1):
                t = world.t_s
                sched.update(t, ctx)
                for ep in endpoints:
                    ep.update(t)
                state = world.state()
                if suite is not None and tick % sensor_every == 0:
                    _deliver_sensors(suite, state, bank, agents, ctx.perception_off)
                for ag in agents:
                    ag.step(t)
                recorder.observe_tilt(state.robot_quat_xyzw)
                tel = None
                if recorder.due(t) or tick == n_ticks:
                    tel = agent_telemetry(agents)
                    sample = recorder.record(state, tel)
                    if rrd is not None:
                        rrd.log_sample(sample)
                if stop_when_done and tel is not None:
                    done_since = (done_since if done_since is not None else t) if _all_done(tel) else None
                    if done_since is not None and t - done_since >= DONE_HOLD_S:
                        sched.note(t, "mission_complete")
                        break
                if tick == n_ticks:
                    break
                world.step(steps_per_tick)
                if bar is not None:
                    _bar_update(bar, world.t_s, time.perf_counter() - wall0)
                if gui:
                    lag = world.t_s - (time.perf_counter() - wall0)
                    if lag > 0:
                        time.sleep(lag)
        except KeyboardInterrupt:
            interrupted = True
            sched.note(world.t_s, "interrupted")
        except Exception as err:   # a part crashed mid-flight: keep the data, report it
            error = f"{type(err).__name__}: {err}"
            sched.note(world.t_s, "error", message=error)
        finally:
            if bar is not None:
                bar.close()
        if len(recorder) == 0 or recorder._cols["t_s"][-1] < world.t_s - 1e-9:
            try:
                recorder.record(world.state(), agent_telemetry(agents))
            except Exception:
                pass
        for ep in endpoints:
            getattr(ep, "close", lambda: None)()
        for ag in agents:
            getattr(getattr(ag, "link", None), "close", lambda: None)()
        for ce in list(getattr(world, "collision_events", []))[:100]:
            extra = {"other": int(ce.j) + 1} if getattr(ce, "j", -1) >= 0 else {}
            sched.note(ce.t_s, "collision", int(ce.i) + 1, contact=ce.kind, **extra)
        if n <= MAX_ROBOTS_STACK_EVENTS:       # phase changes and reactions the stacks report
            for k, ag in enumerate(agents, start=1):
                for ev in list(getattr(getattr(ag, "status", None), "events", None) or [])[:50]:
                    try:
                        t_ev, text = ev
                        sched.note(float(t_ev), "stack", k, text=str(text))
                    except (TypeError, ValueError):
                        continue
        sched.log.sort(key=lambda e: e["t_s"])
        wall = time.perf_counter() - wall0
        data = recorder.data()
        summary = summarize(mission, data, seed=seed, sim_time_s=world.t_s, wall_time_s=wall,
                            collisions=int(getattr(world, "collisions", 0)), max_tilt_deg=recorder.max_tilt_deg,
                            events=sched.log, interrupted=interrupted, error=error,
                            collision_events=[(ce.t_s, ce.i, getattr(ce, "j", -1), ce.kind)
                                              for ce in getattr(world, "collision_events", [])])
        summary["duration_s"] = duration
        return {"summary": summary, "_data": data, "_world": world}
    except BaseException:
        world.close()
        raise


def _deliver_sensors(suite, state, bank, agents, perception_off) -> None:
    """Sample every robot's sensors (batched) and hand each agent its own frame; a robot in a
    perception dropout gets only its load cell."""
    est_fn = getattr(bank, "estimates", None)
    if callable(est_fn):
        estimates = est_fn()
    elif bank is not None:
        estimates = [bank.estimate(i) for i in range(len(agents))]
    else:
        estimates = None
    frames = suite.sample(state, estimates)
    for i, (ag, fr) in enumerate(zip(agents, frames)):
        if fr is None:
            continue
        if perception_off[i]:
            fr.lidar = None
            fr.payload = None
        ag.on_sensors(fr)


def _progress(duration: float, name: str):
    from tqdm import tqdm
    return tqdm(total=round(duration, 1), unit="sim s", desc=name, dynamic_ncols=True,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}{postfix}]")


def _bar_update(bar, t_s: float, wall_s: float) -> None:
    target = round(min(t_s, bar.total), 1)
    if target - bar.n >= 0.5:
        bar.update(target - bar.n)
        bar.set_postfix_str(f"{t_s / max(wall_s, 1e-9):.2f}x real time", refresh=False)
