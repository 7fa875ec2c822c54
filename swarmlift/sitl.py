"""`swarmlift sitl MISSION.yaml`: a mission's world in real time behind PX4-style UDP endpoints
(or, with `--autopilot px4`, as the simulator of one real PX4 SITL instance per robot).

Each vehicle i (robot k = i + 1, MAVLink system id k) gets PX4 SITL's ports (see
sim/mavlink/transport.py, with --base-port B, default 14540):

    offboard API   vehicle binds B+40+i, sends to B+i       MAVSDK: udpin://0.0.0.0:B+i
    ground station vehicle binds B+4030+i, sends to B+10    QGroundControl / mavproxy on 14550
    sensors        SensorFrame JSON datagrams to B+1000+i   (protocol.messages)

A SimulatedSwarm (sim/swarm.py) steps in lockstep inside (physics, autopilot at its rate,
mission events and endpoints every autopilot tick, sensor frames at --sensor-rate, default the
mission's sensors.rate_hz, else its control rate) and sleeps to follow the wall clock at
--speed. If the machine is too slow, simulated time falls behind (the status line says so); it
never skips physics. Ctrl-C or SIGTERM stops cleanly (sockets closed, world closed, exit 0).
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import socket
import sys
import time
from pathlib import Path

import numpy as np

DEFAULT_MISSION = Path(__file__).resolve().parent.parent / "mission" / "five_robots_terrace.yaml"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", nargs="?", default=str(DEFAULT_MISSION),
                   help="mission YAML (default: mission/five_robots_terrace.yaml)")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second (default 1.0)")
    p.add_argument("--base-port", type=int, default=14540, help="PX4 SITL port base (default 14540)")
    p.add_argument("--gcs-port", type=int, default=None, help="ground-station port (default base + 10 = 14550)")
    p.add_argument("--bind", default="127.0.0.1",
                   help="address the vehicle sockets bind (default 127.0.0.1; 0.0.0.0 to accept other hosts)")
    p.add_argument("--seed", type=int, default=None, help="world seed (default: the mission's)")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this many simulated seconds (default: run until Ctrl-C / SIGTERM)")
    p.add_argument("--sensor-rate", type=float, default=None,
                   help="sensor frames per second per robot (default: the mission's sensors.rate_hz, "
                        "else its control rate)")
    p.add_argument("--signing-key-file", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (64 hex digits or 32 raw bytes): unsigned commands and "
                        "setpoints are refused; default: the SWARMLIFT_SIGNING_KEY environment variable, else unsigned")
    p.add_argument("--signing-key", default=None,
                   help="(deprecated: visible in the process list) signing key as 64 hex digits")
    p.add_argument("--command-source", action="append", default=None, metavar="SYS:COMP",
                   help="accept commands and setpoints only from this MAVLink (system, component); SYS 'k' is "
                        "the vehicle's own id (its companion: k:191); repeatable (default: anyone, as PX4)")
    p.add_argument("--autopilot", choices=("model", "px4"), default="model",
                   help="model: PX4-style endpoints on the ports above; px4: one real PX4 SITL instance per robot "
                        "(its own ports: offboard 14540+N, GCS 14550; docs/PX4.md)")
    p.add_argument("--px4", default=None, metavar="DIR", help="PX4 SITL runtime for --autopilot px4 (default: $SWARMLIFT_PX4)")
    p.add_argument("--status-every", type=float, default=5.0, help="wall seconds between status lines (0: off)")
    p.add_argument("--summary", default=None, metavar="FILE",
                   help="on stop, write a JSON summary (final payload and robots, tensions, delivery error, "
                        "real-time factor, link counters) to FILE; the simulator's view, never sent to a stack")


class _Stop:
    def __init__(self):
        self.flag = False
        self.signal = None

    def __call__(self, signum, frame):
        self.flag, self.signal = True, signum


def _load_key(args):
    from protocol.signing import load_key, parse_key
    if args.signing_key is not None:
        return parse_key(args.signing_key, "--signing-key")
    return load_key(args.signing_key_file)


def _parse_sources(items):
    """--command-source values -> [(system id, or None for the vehicle's own id, component id)]."""
    if items is None:
        return None
    out = []
    for item in items:
        sysid, sep, compid = item.partition(":")
        if not sep or not (sysid.isdigit() or sysid == "k") or not compid.isdigit():
            raise ValueError(f"--command-source {item!r}: expected SYS:COMP, e.g. k:191 or 255:190")
        if (sysid != "k" and not 1 <= int(sysid) <= 255) or not 0 <= int(compid) <= 255:
            raise ValueError(f"--command-source {item!r}: system 1..255 (or k), component 0..255")
        out.append((None if sysid == "k" else int(sysid), int(compid)))
    return out


PORT_SPAN = 4030             # the highest port of the plan is base + 4030 + (N - 1) (GCS side)


def _check_options(args, n_robots: int) -> None:
    """Every number and address before a socket is opened; OptionError names the option."""
    from swarmlift import options
    options.number(args.speed, "--speed", gt=0, le=1000)
    options.port(args.base_port, "--base-port", span=PORT_SPAN + n_robots - 1)
    options.port(args.gcs_port, "--gcs-port")
    options.bind_address(args.bind)
    options.seed(args.seed)
    options.number(args.duration, "--duration", gt=0)
    options.number(args.sensor_rate, "--sensor-rate", gt=0, le=500)
    options.number(args.status_every, "--status-every", ge=0)
    options.out_file(args.summary, "--summary")


class SitlRunner:
    """A SimulatedSwarm on UDP (PX4 SITL ports) + the sensor sender, stepped and paced by
    `run_until`. Mission events apply on the world side; the stacks (other processes) are not
    told, so a release opens the world's gripper."""

    def __init__(self, mission, *, seed=None, base_port=14540, gcs_port=None, bind="127.0.0.1",
                 sensor_rate_hz=None, signing_key=None, command_sources=None):
        # imported here: `swarmlift --help` does not load the simulator
        from sim.swarm import SimulatedSwarm

        self.mission = mission
        self.swarm = SimulatedSwarm.sitl(mission, seed, base_port=base_port, gcs_port=gcs_port, bind=bind,
                                         signing_key=signing_key, sensor_rate_hz=sensor_rate_hz,
                                         command_sources=command_sources)
        self.ports = self.swarm.ports
        self.remote = "127.0.0.1" if bind in ("0.0.0.0", "") else bind
        try:
            self.sensor_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sensor_sock.bind((bind, 0))
            self.sensor_sock.setblocking(False)
        except OSError:
            self.swarm.close()
            raise
        self.sensor_frames_sent = 0
        self.tick = 0
        self.max_payload_alt_m = -math.inf
        self.wall_s = 0.0

    def describe(self) -> str:
        lines = []
        for i, p in enumerate(self.ports):
            lines.append(f"  vehicle {i + 1} (sysid {i + 1}): offboard API udp {p.offboard_remote} (vehicle port "
                         f"{p.offboard_local}) | GCS udp {p.gcs_remote} (vehicle port {p.gcs_local}) | "
                         f"sensors udp {p.sensor}")
        p = self.ports[0]
        lines.append(f"  connect: MAVSDK udpin://0.0.0.0:{p.offboard_remote}  pymavlink udpin:127.0.0.1:"
                     f"{p.offboard_remote}  GCS listens on {p.gcs_remote}")
        return "\n".join(lines)

    def step_tick(self) -> None:
        """Events and endpoints, sensor frames when due, then one autopilot tick of physics."""
        tick = self.swarm.begin_tick()
        self.max_payload_alt_m = max(self.max_payload_alt_m, float(tick.truth.payload_pos_m[2]))
        if tick.frames is not None:
            self._send_sensors(tick.frames)
        self.swarm.end_tick()
        self.tick += 1

    def _send_sensors(self, frames) -> None:
        for i, frame in enumerate(frames):
            try:
                self.sensor_sock.sendto(frame.to_json(), (self.remote, self.ports[i].sensor))
                self.sensor_frames_sent += 1
            except OSError:
                pass                 # nobody listening, or a frame too large: drop it

    def run_until(self, stop, speed: float = 1.0, duration_s=None, status_every_s: float = 5.0, out=sys.stdout):
        """Step paced to the wall clock until stop.flag or duration_s of simulated time."""
        wall0, t0 = time.monotonic(), self.swarm.t_s
        next_status = wall0 + status_every_s if status_every_s > 0 else math.inf
        while not stop.flag and (duration_s is None or self.swarm.t_s < duration_s - 1e-9):
            self.step_tick()
            now = time.monotonic()
            ahead = wall0 + (self.swarm.t_s - t0) / speed - now
            if ahead > 0:
                time.sleep(ahead)
            if now >= next_status:
                lag = -ahead if ahead < 0 else 0.0
                print(f"t={self.swarm.t_s:8.2f} s  real-time factor {(self.swarm.t_s - t0) / (now - wall0):.2f}"
                      f"  behind {lag:.2f} s", file=out, flush=True)
                next_status = now + status_every_s
        self.wall_s += time.monotonic() - wall0

    def summary(self) -> dict:
        """The simulator's view of the flight at this moment (ground truth: for reports and tests)."""
        st = self.swarm.status()
        links = st.link_stats
        return {**self._world_summary(st.t_s, st.truth, st.collisions, st.collision_events),
                "events": [e.log_entry() for e in self.swarm.event_log()],
                "armed": st.armed.tolist(), "sensor_frames_sent": self.sensor_frames_sent,
                "rx_messages": [x.rx_messages for x in links], "rx_bad_frames": [x.rx_bad_frames for x in links],
                "setpoints_accepted": [x.setpoints_accepted for x in links],
                "setpoints_rejected": [x.setpoints_rejected for x in links]}

    def _world_summary(self, t_s: float, s, collisions: int, collision_events) -> dict:
        """The summary's world part: payload, robots, tensions, delivery error, contacts, pace."""
        from swarmlift.report.summary import delivery_target_m
        target = delivery_target_m(self.mission)
        err = None if target is None else float(np.linalg.norm(s.payload_pos_m - target))
        return {"mission": self.mission.name, "sim_time_s": float(t_s), "wall_time_s": self.wall_s,
                "realtime_factor": float(t_s / self.wall_s) if self.wall_s > 0 else None,
                "final_payload_m": s.payload_pos_m.tolist(), "final_payload_speed_m_s":
                float(np.linalg.norm(s.payload_vel_m_s)), "max_payload_altitude_m":
                self.max_payload_alt_m if math.isfinite(self.max_payload_alt_m) else None,
                "delivery_target_m": None if target is None else target.tolist(), "delivery_error_m": err,
                "robot_pos_m": s.robot_pos_m.tolist(), "tension_n": s.tension_n.tolist(),
                "attached": s.attached.tolist(), "collisions": int(collisions),
                "collision_events": [[e.t_s, e.kind, e.i + 1, e.j + 1 if e.j >= 0 else None]
                                     for e in collision_events]}

    def close(self) -> None:
        self.sensor_sock.close()
        self.swarm.close()


PX4_TRUTH_EVERY = 25         # steps (4 ms each) between the summary's truth samples: 10 Hz


class Px4SitlRunner(SitlRunner):
    """`--autopilot px4`: the world as simulator of one real PX4 instance per robot (sim/px4),
    paced to the wall clock; clients talk to PX4 itself (offboard 14540+N). No mission events,
    no sensor frames (PX4 knows neither); `summary()` is the world's view, as the model's."""

    def __init__(self, mission, *, seed=None, px4=None):      # no super().__init__: no UDP endpoints of ours
        from sim.px4.session import Px4Sim
        self.mission = mission
        self.swarm = Px4Sim(mission, seed, px4=px4, sysids=list(range(1, mission.robot_count + 1)))
        self.tick = 0
        self.max_payload_alt_m = -math.inf
        self.wall_s = 0.0
        self.sensor_frames_sent = 0

    def describe(self) -> str:
        return "\n".join(f"  vehicle {i + 1} (sysid {i + 1}): PX4 instance {n}, offboard API udp {port} "
                         f"(MAVSDK udpin://0.0.0.0:{port}), GCS udp 14550"
                         for i, (n, port) in enumerate(zip(self.swarm.instance_numbers, self.swarm.offboard_ports)))

    def step_tick(self) -> None:
        self.swarm.step()
        if self.tick % PX4_TRUTH_EVERY == 0:
            self.max_payload_alt_m = max(self.max_payload_alt_m, float(self.swarm.world.state().payload_pos_m[2]))
        self.tick += 1

    def summary(self) -> dict:
        """The world's view (as SitlRunner.summary) and each PX4's armed state; no link counters:
        the clients talk to PX4 itself."""
        w = self.swarm.world
        state = w.state()
        self.max_payload_alt_m = max(self.max_payload_alt_m, float(state.payload_pos_m[2]))
        return {**self._world_summary(w.t_s, state, w.collisions, w.collision_events),
                "armed": self.swarm.bridge.armed.tolist(), "px4_instances": self.swarm.instance_numbers,
                "offboard_ports": self.swarm.offboard_ports}

    def close(self) -> None:
        self.swarm.close()


# Options of the model's endpoints that PX4 decides for itself (its ports, its bind address, its
# MAVLink settings) or that the PX4 route does not offer: refused with --autopilot px4, not ignored.
PX4_REFUSED_OPTIONS = (("base_port", 14540, "--base-port", "PX4 owns its ports: offboard 14540+N, GCS 14550"),
                       ("gcs_port", None, "--gcs-port", "PX4 owns its ports: offboard 14540+N, GCS 14550"),
                       ("bind", "127.0.0.1", "--bind", "PX4 binds its own sockets"),
                       ("sensor_rate", None, "--sensor-rate", "this route sends no SensorFrame JSON"),
                       ("signing_key_file", None, "--signing-key-file", "PX4's links are not signed by swarmlift"),
                       ("signing_key", None, "--signing-key", "PX4's links are not signed by swarmlift"),
                       ("command_source", None, "--command-source", "PX4 decides whom it accepts"))


def px4_refusal(args) -> str | None:
    """The first model-only option given with --autopilot px4, as one line; None if there is none."""
    for attr, default, flag, why in PX4_REFUSED_OPTIONS:
        if getattr(args, attr) != default:
            return f"{flag} is not available with --autopilot px4 ({why}; docs/PX4.md)"
    return None


def run(args) -> int:
    from mission.loader import MissionError, load_mission

    try:
        mission = load_mission(args.mission)
    except MissionError as err:
        from swarmlift.options import mission_refusal
        print(mission_refusal("sitl", args.mission, err), file=sys.stderr)
        return 2
    try:
        _check_options(args, mission.robot_count)
        if args.autopilot == "px4":
            refused = px4_refusal(args)
            if refused:
                raise ValueError(refused)
            key, sources = None, None
            if os.environ.get("SWARMLIFT_SIGNING_KEY"):
                print("swarmlift sitl: SWARMLIFT_SIGNING_KEY is not used with --autopilot px4 (PX4's links are "
                      "not signed by swarmlift)", file=sys.stderr, flush=True)
        else:
            key = _load_key(args)
            sources = _parse_sources(args.command_source)
    except (ValueError, OSError) as err:
        print(f"swarmlift sitl: {err}", file=sys.stderr)
        return 2
    stop = _Stop()
    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    runner = None
    try:
        try:
            if args.autopilot == "px4":
                runner = Px4SitlRunner(mission, seed=args.seed, px4=args.px4)
            else:
                runner = SitlRunner(mission, seed=args.seed, base_port=args.base_port, gcs_port=args.gcs_port,
                                    bind=args.bind, sensor_rate_hz=args.sensor_rate, signing_key=key,
                                    command_sources=sources)
        except (ValueError, OSError, RuntimeError) as err:
            print(f"swarmlift sitl: {err}", file=sys.stderr)
            return 2
        from protocol.signing import exposure_warning, key_id
        warning = exposure_warning(args.bind, key is not None, "swarmlift sitl's vehicle links")
        if warning:
            print(warning, file=sys.stderr, flush=True)
        print(f"swarmlift sitl: mission {mission.name!r}, {mission.robot_count} vehicles, speed {args.speed:g}, "
              f"bind {args.bind}{f', signed (key id {key_id(key)})' if key else ''}"
              f"{', commands only from ' + ' '.join(args.command_source) if sources else ''}", flush=True)
        print(runner.describe(), flush=True)
        print("ready", flush=True)
        rc = 0
        if args.autopilot == "px4":
            from sim.px4.bridge import Px4LinkError
            stalled: tuple[type[BaseException], ...] = (Px4LinkError,)
        else:
            stalled = ()
        try:
            runner.run_until(stop, args.speed, args.duration, args.status_every)
            why = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}.get(stop.signal, "duration reached")
        except stalled as err:               # a PX4 instance stopped answering or exited: say so, keep the summary
            print(f"swarmlift sitl: {err}", file=sys.stderr, flush=True)
            why, rc = "PX4 stopped answering", 1
        if args.autopilot == "px4":
            print(f"swarmlift sitl: stopped ({why}) at t={runner.swarm.t_s:.2f} s", flush=True)
        else:
            st = runner.swarm.status().link_stats
            print(f"swarmlift sitl: stopped ({why}) at t={runner.swarm.t_s:.2f} s; rx {sum(s.rx_messages for s in st)} "
                  f"msgs ({sum(s.rx_bad_frames for s in st)} bad), tx {sum(s.tx_messages for s in st)} msgs, "
                  f"{runner.sensor_frames_sent} sensor frames", flush=True)
        if args.summary:
            import json
            try:
                Path(args.summary).write_text(json.dumps(runner.summary(), indent=1))
            except OSError as err:
                print(f"swarmlift sitl: cannot write --summary: {err}", file=sys.stderr)
                return 2
        return rc
    finally:
        if runner is not None:
            runner.close()
        for s, h in old.items():
            signal.signal(s, h)
