"""Lockstep flight: a SimulatedSwarm (sim/swarm.py: world, autopilots, MAVLink endpoints on memory
pipes, sensors, the world side of mission events) and one flight stack per robot on the other
end of each pipe, all stepped on simulated time, with a flight recorder and the flight report.

Per control tick (controller.control_rate_hz, 50 Hz by default):
    swarm.begin_tick(tell): events (release/join told to the stacks) -> endpoints.update(t)
    -> sensor frames when due;  agents.on_sensors / agents.step(t);  recorder (at report.rate_hz);
    swarm.end_tick(): physics (the autopilot inside at its own rate)
Nothing reads the wall clock except the progress bar, the GUI pacing and `wall_time_s`, so one
seed gives one flight.
"""
from __future__ import annotations

import glob
import math
import os
import shutil
import time
from pathlib import Path
from typing import Callable, Protocol, Sequence

import numpy as np

from flightstack.agent import Agent
from flightstack.link import open_link
from flightstack.phases import AgentStatus, Phase
from mission.schema import Mission
from protocol.messages import SensorFrame
from protocol.transport import ByteTransport
from sim.swarm import (
    EventRecord,
    SimulatedSwarm,
    StackNotice,
    VehicleSide,
    mavlink_sysid,
)
from swarmlift.report.recorder import FlightRecorder, RobotTelemetry
from swarmlift.report.summary import summarize

DONE_HOLD_S = 2.0              # stop early once every stack has reported done for this long
MAX_ROBOTS_STACK_EVENTS = 20   # summary.json lists the stacks' own phase changes up to this swarm size
MAX_STACK_EVENTS = 50          # ... and at most this many per stack
AUTOPILOTS = ("model", "px4")  # the PX4-style model in the world (sim/autopilot) or real PX4 SITL (sim/px4)


class FlightStack(Protocol):
    """What the runner uses of one robot's flight stack (flightstack.agent.Agent)."""
    status: AgentStatus

    def on_sensors(self, frame: SensorFrame) -> None: ...

    def step(self, now_s: float) -> None: ...

    def on_event(self, event) -> bool: ...

    def close(self) -> None: ...


AgentFactory = Callable[[Mission, int, ByteTransport], FlightStack]   # (mission, robot 1-based, its pipe)
SwarmFactory = Callable[..., VehicleSide]                              # (mission, seed, gui=bool)


def memory_link_agent(mission: Mission, robot: int, transport: ByteTransport) -> Agent:
    """Robot `robot`'s real flight stack, its MAVLink link on `transport` (the swarm's pipe)."""
    return Agent(mission, robot, open_link("memory://", mavlink_sysid(robot), transport=transport))


def px4_swarm_factory(px4: str | os.PathLike | None = None, ulog_dir: Path | None = None, *,
                      boot: bool = True, barrier: bool = False,
                      quiescence: bool = False, quiescence_flight: str = "full",
                      set_origin: bool = True) -> SwarmFactory:
    """make_swarm for real PX4 autopilots (sim.px4.swarm.Px4Swarm), ULogs kept in ulog_dir;
    `boot` / `barrier` / `quiescence`: Px4Swarm's frozen-world boot, per-tick TIMESYNC barrier,
    quiescence barrier (`quiescence_flight`: what of it stays after the boot, sim/px4/quiescence.FLIGHT_MODES);
    `set_origin=False`: the swarm leaves each PX4's EKF origin where its first fix put it."""
    def make(mission: Mission, seed: int, *, gui: bool = False) -> VehicleSide:
        from sim.px4.swarm import Px4Swarm
        return Px4Swarm(mission, seed, px4=px4, gui=gui, ulog_dir=ulog_dir, boot=boot, barrier=barrier,
                        quiescence=quiescence, quiescence_flight=quiescence_flight, set_origin=set_origin)
    return make


def agent_telemetry(agents: Sequence[FlightStack]) -> RobotTelemetry:
    """Batch what every agent's `status` reports (NaN where a reference is not set yet)."""
    return status_telemetry([ag.status for ag in agents])


def status_telemetry(statuses: Sequence) -> RobotTelemetry:
    """Batch the stacks' statuses (AgentStatus or StackTelemetry: position_ref_m, virtual_node_m,
    payload_ref_m, phase, neighbours_seen)."""
    n = len(statuses)
    ref, node, pref = np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    mode = []
    seen = np.zeros(n)
    for i, st in enumerate(statuses):
        seen[i] = st.neighbours_seen
        if st.position_ref_m is not None:
            ref[i] = st.position_ref_m
        if st.virtual_node_m is not None:
            node[i] = st.virtual_node_m
        if st.payload_ref_m is not None:
            pref[i] = st.payload_ref_m
        mode.append(Phase(st.phase).value)
    return RobotTelemetry(ref, node, pref, mode, seen)


def _all_done(tel: RobotTelemetry) -> bool:
    return bool(tel.mode) and all(m == Phase.DONE.value for m in tel.mode)


class _Outputs:
    """Writes into a hidden sibling directory and renames it to `out_dir` at the end, so an
    output directory is either complete or absent."""

    def __init__(self, out_dir: Path):
        self.final = Path(out_dir)
        if self.final.exists() and any(self.final.iterdir()):
            raise FileExistsError(f"{self.final}: output directory exists and is not empty")
        self.final.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.final.parent / f".{self.final.name}.partial-{os.getpid()}"
        self._sweep_stale()
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.tmp.mkdir()

    def _sweep_stale(self) -> None:
        """Remove this folder's partial siblings left by processes that no longer run (killed
        with SIGKILL or by a power cut: nothing inside them could be completed)."""
        for p in self.final.parent.glob(f".{glob.escape(self.final.name)}.partial-*"):
            pid = p.name.rsplit("-", 1)[-1]
            if pid.isdigit() and int(pid) != os.getpid() and not _process_alive(int(pid)):
                shutil.rmtree(p, ignore_errors=True)

    def commit(self) -> Path:
        if self.final.exists():
            self.final.rmdir()      # empty (checked above)
        os.replace(self.tmp, self.final)
        return self.final

    def abandon(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True          # exists (another user's), or cannot tell: keep its folder
    return True


def fly(mission: Mission, out_dir: Path | None = None, seed: int | None = None, *,
        progress: bool = False, duration_s: float | None = None, gui: bool = False, live: bool = False,
        stop_when_done: bool = True, make_swarm: SwarmFactory | None = None,
        make_agent: AgentFactory = memory_link_agent, autopilot: str = "model",
        px4: str | os.PathLike | None = None, workers: int | str = 1, px4_quiescence: bool = False) -> dict:
    """Fly `mission` in lockstep; returns the summary.json dict. With `out_dir`, also writes
    summary.json, timeseries.csv, telemetry.rrd and the PNG plots there (atomically).
    Ctrl-C ends the flight early: the outputs are still written, with `interrupted: true`.
    `make_swarm(mission, seed, gui=...)` / `make_agent(mission, robot, transport)` build the
    vehicle side and each robot's flight stack (tests pass stand-ins; None: `SimulatedSwarm.lockstep`
    for the model, `px4_swarm_factory(px4, ...)` for PX4; a given make_swarm is used as it is). `autopilot="px4"` flies
    real PX4 SITL instances instead of the PX4-style model (sim/px4, runtime from `px4` or
    SWARMLIFT_PX4; their ULog files go to <out_dir>/px4/; `px4_quiescence`: Px4Swarm's quiescence
    barrier with PX4 on one CPU, the same seed then flew the same flight in every repeat measured;
    ignored when `make_swarm` is given) on a time base shifted by
    PX4_STARTUP_ALLOWANCE_S (`duration_s` counts on the mission's own time base). `workers` N > 1
    (or "auto": one per usable core) flies with N processes: this one (world, vehicle side) and
    N - 1 forked workers running the flight stacks (swarmlift/stacks.py); the flight is the same
    bit for bit."""
    seed = mission.seed if seed is None else int(seed)
    from swarmlift.stacks import resolve_workers
    procs = resolve_workers(workers, mission.robot_count)
    if procs > 1 and autopilot != "model":
        raise ValueError(f"workers > 1 needs the model autopilot (lockstep pipes), got autopilot={autopilot!r}")
    duration = float(duration_s if duration_s is not None else mission.duration_s)
    if autopilot not in AUTOPILOTS:
        raise ValueError(f"autopilot must be one of {AUTOPILOTS}, got {autopilot!r}")
    if px4_quiescence and autopilot != "px4":
        raise ValueError(f"px4_quiescence needs autopilot='px4', got autopilot={autopilot!r}")
    shift = 0.0
    if autopilot == "px4":
        from mission.timebase import shift_time_base
        from sim.px4.session import PX4_STARTUP_ALLOWANCE_S
        shift = PX4_STARTUP_ALLOWANCE_S
        mission, duration = shift_time_base(mission, shift), duration + shift
    out = _Outputs(out_dir) if out_dir is not None else None
    if make_swarm is None:
        make_swarm = (px4_swarm_factory(px4, out.tmp / "px4" if out is not None else None, quiescence=px4_quiescence)
                      if autopilot == "px4"
                      else SimulatedSwarm.lockstep)
    rrd = None
    try:
        if out is not None and mission.report.rrd or live:
            from swarmlift.report.rrd import RrdLogger
            rrd = RrdLogger(mission, out.tmp / "telemetry.rrd" if (out and mission.report.rrd) else None, live=live)
        summary, data = _run(mission, seed, duration, make_swarm, make_agent, rrd, progress, gui, stop_when_done,
                             procs)
        if shift:
            summary["time_base_shift_s"] = shift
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


def _write_outputs(d: Path, mission: Mission, data, summary: dict) -> None:
    import json

    from swarmlift.report.csv_writer import write_timeseries_csv
    write_timeseries_csv(d / "timeseries.csv", data)
    if mission.report.plots:
        from swarmlift.report.plots import write_plots
        write_plots(d, data, mission.name, summary.get("events"), mission.world.platforms)
    (d / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    (d / "mission.json").write_text(mission.resolved_json() + "\n")


def _run(mission: Mission, seed: int, duration: float, make_swarm: SwarmFactory, make_agent: AgentFactory,
         rrd, progress: bool, gui: bool, stop_when_done: bool, procs: int = 1):
    from swarmlift.stacks import LocalStacks, WorkerStacks
    wall0 = time.perf_counter()
    n = mission.robot_count
    swarm = make_swarm(mission, seed, gui=gui)
    stacks = None
    try:
        sensing_ahead = False
        if procs > 1:
            # the sensor frames are sampled in the workers too, next to the stacks (geometric LiDAR)
            suite = swarm.sense_elsewhere() if isinstance(swarm, SimulatedSwarm) else None
            sensing_ahead = suite is not None
            stacks = WorkerStacks(mission, make_agent, swarm.companion_transports(), procs - 1, sensors=suite)
        else:
            agents: list[FlightStack] = []
            stacks = LocalStacks(agents)
            for k in range(1, n + 1):
                agents.append(make_agent(mission, k, swarm.companion_transport(k - 1)))

        def tell(notice: StackNotice) -> bool:
            return stacks.on_event(notice.robot, notice.event)

        ctrl_hz = mission.controller.control_rate_hz
        # record every k-th control tick (evenly spaced samples at or below report.rate_hz)
        recorder = FlightRecorder(n, ctrl_hz / max(1, math.ceil(ctrl_hz / mission.report.rate_hz - 1e-9)))
        n_ticks = int(math.ceil(duration * mission.physics_rate_hz / swarm.steps_per_tick - 1e-9))
        notes: list[EventRecord] = []            # the runner's own: mission_complete, interrupted, error
        bar = _progress(duration, mission.name) if progress else None
        interrupted, error, done_since = False, None, None
        try:
            for tick in range(n_ticks + 1):
                tk = swarm.begin_tick(tell)
                t = tk.t_s
                want = recorder.due(t) or tick == n_ticks
                stacks.sense(tk.frames, tk.sense)
                stacks.start(t, want)       # workers: they step while this process runs the physics
                # A sample reads the stacks' status of this tick, so it waits for them, unless this
                # tick cannot end the flight: then it is taken after the overlapped physics, from the
                # truth snapshot of before it (a fresh copy) and the status the workers return.
                late = (want and stacks.overlaps and tick < n_ticks
                        and DONE_HOLD_S > 0 and not (stop_when_done and done_since is not None))
                if not late and (want or not stacks.overlaps):
                    stacks.finish()
                recorder.observe_tilt(tk.truth.robot_quat_xyzw)
                if want and not late:
                    done_since, stop = _sample(recorder, rrd, tk.truth, stacks, stop_when_done, done_since, t)
                    if stop:
                        notes.append(EventRecord.at(t, "mission_complete"))
                        break
                if tick == n_ticks:
                    break
                swarm.end_tick()
                if sensing_ahead:           # the workers sample the next frames while this process runs its events and endpoints
                    stacks.sense_ahead(swarm.sense_ahead())
                part = recorder.record_truth(tk.truth) if late else None    # its truth half while the workers may still step
                stacks.finish()             # the stacks' writes of this tick, at its clock
                if late:                    # done_since was None: this sample cannot stop the flight
                    done_since, _ = _sample(recorder, rrd, tk.truth, stacks, stop_when_done, done_since, t, part)
                if bar is not None:
                    _bar_update(bar, swarm.t_s, time.perf_counter() - wall0)
                if gui:
                    lag = swarm.t_s - (time.perf_counter() - wall0)
                    if lag > 0:
                        time.sleep(lag)
        except KeyboardInterrupt:
            interrupted = True
            notes.append(EventRecord.at(swarm.t_s, "interrupted"))
        except Exception as err:   # a part crashed mid-flight: keep the data, report it
            error = f"{type(err).__name__}: {err}"
            notes.append(EventRecord.at(swarm.t_s, "error", message=error))
        finally:
            if bar is not None:
                bar.close()
        if recorder.last_t_s is None or recorder.last_t_s < swarm.t_s - 1e-9:
            try:
                recorder.record(swarm.truth(), status_telemetry(stacks.statuses()))
            except Exception:
                pass
        status = swarm.status()
        log = swarm.event_log() + notes + swarm.collision_log()
        if n <= MAX_ROBOTS_STACK_EVENTS:       # phase changes and reactions the stacks report
            for k, st in enumerate(stacks.statuses(), start=1):
                log += [EventRecord.at(t_ev, "stack", k, text=str(text))
                        for t_ev, text in st.events[:MAX_STACK_EVENTS]]
        log.sort(key=lambda e: e.t_s)
        data = recorder.data()
        summary = summarize(mission, data, seed=seed, sim_time_s=status.t_s, wall_time_s=time.perf_counter() - wall0,
                            collisions=status.collisions, max_tilt_deg=recorder.max_tilt_deg,
                            events=[e.log_entry() for e in log], interrupted=interrupted, error=error,
                            collision_events=[(ce.t_s, ce.i, ce.j, ce.kind) for ce in status.collision_events])
        summary["duration_s"] = duration
        return summary, data
    finally:
        try:
            if stacks is not None:
                stacks.close()
        finally:
            swarm.close()


def _sample(recorder, rrd, truth, stacks, stop_when_done: bool, done_since, t: float, part: dict | None = None):
    """Record one sample (truth + the stacks' status of tick t; `part`: its truth half taken
    already, `FlightRecorder.record_truth`); returns (done_since, stop): the flight stops once
    every stack has reported done for DONE_HOLD_S."""
    tel = stacks.robot_telemetry()
    sample = recorder.record(truth, tel) if part is None else recorder.record_status(part, tel)
    if rrd is not None:
        rrd.log_sample(sample)
    if not stop_when_done:
        return done_since, False
    done_since = (done_since if done_since is not None else t) if _all_done(tel) else None
    return done_since, done_since is not None and t - done_since >= DONE_HOLD_S


def _progress(duration: float, name: str):
    from tqdm import tqdm
    return tqdm(total=round(duration, 1), unit="sim s", desc=name, dynamic_ncols=True,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}{postfix}]")


def _bar_update(bar, t_s: float, wall_s: float) -> None:
    target = round(min(t_s, bar.total), 1)
    if target - bar.n >= 0.5:
        bar.update(target - bar.n)
        bar.set_postfix_str(f"{t_s / max(wall_s, 1e-9):.2f}x real time", refresh=False)
