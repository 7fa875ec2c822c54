"""SimulatedSwarm: the vehicle side of a flight in one object.

World (PyBullet physics with one PX4-style autopilot per robot: the world's AutopilotBank) + one
PX4-compatible MAVLink VehicleEndpoint per robot + the sensor suite + the world side of the
mission's events + the seeds. A runner (swarmlift/fly.py lockstep, swarmlift/sitl.py real time)
only moves bytes and frames and records:

    tick = swarm.begin_tick(tell)   # events due (told ones through `tell`), endpoints.update(t),
                                    # ground truth, sensor frames when due
    ... stacks read/write their links, get tick.frames, step; the runner records tick.truth ...
    swarm.end_tick()                # physics: steps_per_tick steps (autopilot inside at its rate)

Two builds: `lockstep` (memory transports: `companion_transport(i)` is the byte pipe robot
i + 1's flight stack opens its link on) and `sitl` (UDP endpoints on PX4 SITL's port scheme,
`ports`). Seeds: SeedSequence(seed).spawn -> child 0 wind, 1 autopilot (both drawn by World),
2 sensors; one seed is one flight, bit for bit.

What a runner may use is what a PX4 firmware bridge could provide too: bytes on per-robot
links, sensor frames, typed notices and event records, a truth/status snapshot.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Protocol, Self

import numpy as np

from mission.schema import Mission
from protocol.link_model import LinkParams
from protocol.messages import SensorFrame
from protocol.transport import ByteTransport, MemoryTransport
from sim.bodies import CollisionEvent
from sim.autopilot.api import SwarmEstimates
from sim.autopilot.failure_injection import FailureInjector
from sim.mavlink.endpoint import EndpointStats, VehicleEndpoint, update_endpoints
from sim.mavlink.transport import (
    Px4SitlPorts,
    UdpTransport,
    check_port_plan,
    px4_sitl_ports,
)
from sim.sensors import SensorSuite
from sim.state import WorldState
from sim.swarm_events import (
    DatagramLinkGate,
    EventRecord,
    LinkGate,
    MissionEvents,
    StackNotice,
    Tell,
    nobody_listens,
)
from sim.world import World

SENSOR_SEED_CHILD = 2      # SeedSequence(seed).spawn(3)[2]; World uses children 0 (wind) and 1 (autopilot)
MAX_COLLISIONS_LOGGED = 100

__all__ = ["EventRecord", "SenseInputs", "SenseRequest", "SimulatedSwarm", "StackNotice", "SwarmStatus", "SwarmTick",
           "VehicleSide", "mask_dropouts", "mavlink_sysid", "sensor_frames"]


def mavlink_sysid(robot: int) -> int:
    """MAVLink system id of robot k: k for k <= 255; wrapped beyond (lockstep pipes are point to
    point, so larger swarms only need ids unique per link)."""
    return (int(robot) - 1) % 255 + 1


def link_params(mission: Mission, robot: int) -> LinkParams | None:
    """Robot `robot`'s link model (robots.defaults or its list entry; None: a perfect link)."""
    m = mission.robot(robot).link_model
    return None if m is None else m.params()


def link_seed(seed: int, robot: int) -> tuple[str, int, int]:
    """The seed of robot `robot`'s link streams: the mission seed and the robot."""
    return ("mission", int(seed), int(robot))


def sensor_rng(seed: int) -> np.random.Generator:
    """The sensor suite's random stream for `seed`."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(SENSOR_SEED_CHILD + 1)[SENSOR_SEED_CHILD])


@dataclass(frozen=True)
class SenseInputs:
    """What the sensor suite samples one tick's frames from: the truth snapshot and the
    autopilots' estimates (their attitudes de-rotate the body-frame measurements; None: perfect)."""
    truth: WorldState
    estimates: SwarmEstimates | None


@dataclass(frozen=True)
class SenseRequest:
    """A tick's frames to be sampled elsewhere (`SimulatedSwarm.sense_elsewhere`): the inputs and
    which robots are in a perception dropout (index i = robot i + 1)."""
    inputs: SenseInputs
    perception_off: tuple[bool, ...]


def sensor_frames(suite: SensorSuite, inputs: SenseInputs) -> list[SensorFrame]:
    """Every robot's frame of one tick, before dropouts (`mask_dropouts`)."""
    return suite.sample(inputs.truth, inputs.estimates)


def mask_dropouts(frames: Sequence[SensorFrame], perception_off: Sequence[bool]) -> list[SensorFrame]:
    """A robot in a perception dropout gets only its load cell."""
    return [replace(fr, lidar=None, payload=None) if off else fr for fr, off in zip(frames, perception_off)]


@dataclass(frozen=True)
class SwarmTick:
    """What one tick hands the runner (after events and endpoints, before physics)."""
    t_s: float
    truth: WorldState                          # ground truth now (the report's view, never a stack's)
    frames: list[SensorFrame] | None           # index i = robot i + 1; None: no frame due this tick (or sampled elsewhere)
    sense: SenseRequest | None = None          # sense_elsewhere(): this tick's frames to be sampled there


@dataclass(frozen=True)
class SwarmStatus:
    """The simulator's view at one moment (for reports and tests)."""
    t_s: float
    truth: WorldState
    armed: np.ndarray                          # (N,) bool
    link_stats: list[EndpointStats]            # per robot: the vehicle endpoint's counters
    collisions: int                            # counted contact events
    collision_events: list[CollisionEvent]


class VehicleSide(Protocol):
    """What runners use of a swarm (SimulatedSwarm; a PX4-firmware bridge would implement the same)."""
    n: int
    steps_per_tick: int

    @property
    def t_s(self) -> float: ...

    def companion_transport(self, i: int) -> ByteTransport: ...

    def begin_tick(self, tell: Tell = nobody_listens) -> SwarmTick: ...

    def end_tick(self) -> None: ...

    def truth(self) -> WorldState: ...

    def status(self) -> SwarmStatus: ...

    def event_log(self) -> list[EventRecord]: ...

    def collision_log(self, limit: int = MAX_COLLISIONS_LOGGED) -> list[EventRecord]: ...

    def close(self) -> None: ...


def collision_records(world: World, limit: int = MAX_COLLISIONS_LOGGED) -> list[EventRecord]:
    """The world's first `limit` counted contacts as event records (summary.json "collision")."""
    out = []
    for ce in world.collision_events[:limit]:
        other = {"other": ce.j + 1} if ce.j >= 0 else {}
        out.append(EventRecord.at(ce.t_s, "collision", ce.i + 1, contact=ce.kind, **other))
    return out


class SimulatedSwarm:
    """See the module docstring. The constructor takes built parts (tests pass stand-ins);
    `lockstep()` and `sitl()` build the real ones."""

    def __init__(self, mission: Mission, world: World, endpoints: Sequence[VehicleEndpoint],
                 events: MissionEvents, sensors: SensorSuite, *, seed: int, steps_per_tick: int,
                 sensor_every: int, companions: Sequence[ByteTransport] = (),
                 ports: Sequence[Px4SitlPorts] = (),
                 endpoint_update: Callable[[Sequence[VehicleEndpoint], float], None] = update_endpoints):
        if len(endpoints) != mission.robot_count or len(events.gates) != mission.robot_count:
            raise ValueError(f"{mission.robot_count} robots need as many endpoints and link gates, "
                             f"got {len(endpoints)} and {len(events.gates)}")
        self.mission, self.world, self.endpoints, self.events, self.sensors = mission, world, list(endpoints), events, sensors
        self.n = mission.robot_count
        self.seed = int(seed)
        self.steps_per_tick = int(steps_per_tick)
        self.sensor_every = int(sensor_every)
        self.ports = list(ports)
        self._companions = list(companions)
        self._tick = 0
        self._sense_elsewhere = False
        self._ahead_truth: tuple[int, WorldState] | None = None   # (world version, sense_ahead's snapshot)
        self._endpoint_update = endpoint_update   # every endpoint's update(t), telemetry batched (tests: fakes)

    # ------------------------------------------------------------------ builds
    @classmethod
    def lockstep(cls, mission: Mission, seed: int | None = None, *, gui: bool = False) -> SimulatedSwarm:
        """Memory transports, one tick per flight-stack control period (controller.control_rate_hz),
        sensor frames every round(control rate / sensors.rate_hz) ticks (every tick if unset)."""
        seed = mission.seed if seed is None else int(seed)
        world = World(mission, seed=seed, gui=gui)
        try:
            bank = _autopilot(world)
            pairs = [MemoryTransport.pair() for _ in range(mission.robot_count)]
            gates = [LinkGate(companion, link_params(mission, i + 1), seed=link_seed(seed, i + 1),
                              clock=lambda: world.t_s)      # simulated time
                     for i, (_, companion) in enumerate(pairs)]   # at the stack's end, both ways
            events = MissionEvents(mission.events, world, gates)
            failures = FailureInjector(bank.params, events, bank.est)
            endpoints = [VehicleEndpoint(i, bank, vehicle, mission.home, events.gripper,
                                         gnss_accuracy_m=mission.sensors.gnss_noise_m, sysid=mavlink_sysid(i + 1),
                                         failures=failures)
                         for i, (vehicle, _) in enumerate(pairs)]
            sensors = _sensors(mission, world, seed)
            ctrl_hz = mission.controller.control_rate_hz
            return cls(mission, world, endpoints, events, sensors, seed=seed,
                       steps_per_tick=max(1, round(mission.physics_rate_hz / ctrl_hz)),
                       sensor_every=max(1, round(ctrl_hz / (mission.sensors.rate_hz or ctrl_hz))),
                       companions=gates)
        except BaseException:
            world.close()
            raise

    @classmethod
    def sitl(cls, mission: Mission, seed: int | None = None, *, base_port: int = 14540,
             gcs_port: int | None = None, bind: str = "127.0.0.1", signing_key: bytes | None = None,
             sensor_rate_hz: float | None = None,
             command_sources: Sequence[tuple[int | None, int]] | None = None) -> SimulatedSwarm:
        """UDP endpoints on PX4 SITL's ports (sim/mavlink/transport.px4_sitl_ports): per vehicle
        an offboard-API link (the one a link loss cuts) and a GCS link. One tick per autopilot
        period; sensor frames at sensor_rate_hz (default: sensors.rate_hz, else the control rate).
        One autopilot tick of physics runs before the first tick, so the first telemetry carries
        an estimate. command_sources: None (anyone may command, as PX4) or the (system, component)
        ids each vehicle obeys; system None stands for that vehicle's own id (its companion)."""
        n = mission.robot_count
        check_port_plan(n, base_port, gcs_port)
        seed = mission.seed if seed is None else int(seed)
        world = World(mission, seed=seed)
        udp: list[UdpTransport] = []
        try:
            bank = _autopilot(world)
            remote = "127.0.0.1" if bind in ("0.0.0.0", "") else bind
            ports = [px4_sitl_ports(i, base_port, gcs_port) for i in range(n)]
            gates, gcs = [], []
            for i, p in enumerate(ports):
                udp.append(UdpTransport(p.offboard_local, p.offboard_remote, bind=bind, remote_host=remote, name="offboard"))
                gates.append(DatagramLinkGate(udp[-1], link_params(mission, i + 1), seed=link_seed(seed, i + 1)))
                udp.append(UdpTransport(p.gcs_local, p.gcs_remote, bind=bind, remote_host=remote, name="gcs"))
                gcs.append(udp[-1])
            events = MissionEvents(mission.events, world, gates)
            failures = FailureInjector(bank.params, events, bank.est)
            endpoints = [VehicleEndpoint(i, bank, [gates[i], gcs[i]], mission.home, events.gripper,
                                         signing_key=signing_key, gnss_accuracy_m=mission.sensors.gnss_noise_m,
                                         sysid=mavlink_sysid(i + 1), failures=failures,
                                         command_sources=None if command_sources is None else
                                         [(mavlink_sysid(i + 1) if s is None else s, c) for s, c in command_sources])
                         for i in range(n)]
            sensors = _sensors(mission, world, seed)
            tick_hz = 1.0 / (world.dt_s * world.ap_every)
            rate = float(sensor_rate_hz or mission.sensors.rate_hz or mission.controller.control_rate_hz)
            swarm = cls(mission, world, endpoints, events, sensors, seed=seed, steps_per_tick=world.ap_every,
                        sensor_every=max(1, round(tick_hz / rate)), ports=ports)
        except BaseException:
            for tr in udp:
                tr.close()
            world.close()
            raise
        swarm.end_tick()
        return swarm

    # ------------------------------------------------------------------ links
    def companion_transport(self, i: int) -> ByteTransport:
        """Robot i + 1's end of its stack <-> autopilot byte pipe (lockstep builds only)."""
        if not self._companions:
            raise RuntimeError("this swarm talks UDP (sitl): its flight stacks connect to `ports`")
        return self._companions[i]

    def companion_transports(self) -> list[ByteTransport]:
        return [self.companion_transport(i) for i in range(self.n)]

    # ------------------------------------------------------------------ stepping
    @property
    def t_s(self) -> float:
        return self.world.t_s

    @property
    def tick_s(self) -> float:
        return self.steps_per_tick * self.world.dt_s

    def begin_tick(self, tell: Tell = nobody_listens) -> SwarmTick:
        """Mission events due now (release/join told through `tell`, whose answer decides who
        opens the gripper), every endpoint's update(t), the truth snapshot and, when due, one
        sensor frame per robot (a robot in a perception dropout gets only its load cell)."""
        t = self.world.t_s
        self.events.update(t, tell)
        for gate in self.events.gates:        # frames due now reach the far end before it reads
            gate.pump()
        self._endpoint_update(self.endpoints, t)
        ahead, self._ahead_truth = self._ahead_truth, None
        # the snapshot sense_ahead took stands if nothing changed the world since (a fresh copy
        # nobody else holds but the sample inputs sent ahead, which compare by identity)
        truth = ahead[1] if ahead is not None and ahead[0] == self.world.version else self.world.state()
        frames = request = None
        if self._tick % self.sensor_every == 0:
            inputs = self._sense_inputs(truth)
            if self._sense_elsewhere:
                request = SenseRequest(inputs, tuple(self.events.perception_off))
            else:
                frames = mask_dropouts(sensor_frames(self.sensors, inputs), self.events.perception_off)
        self._tick += 1
        return SwarmTick(t, truth, frames, request)

    def end_tick(self) -> None:
        """Physics for one tick (the autopilot runs inside at its own rate)."""
        self.world.step(self.steps_per_tick)

    def _sense_inputs(self, truth: WorldState) -> SenseInputs:
        bank = self.world.autopilot
        return SenseInputs(truth, bank.estimates() if bank is not None else None)

    # ------------------------------------------------------------------ sensors in another process
    def sense_elsewhere(self) -> SensorSuite | None:
        """Hand the sampling of the frames to another process: from now on `begin_tick` returns
        `frames=None` and, on ticks with frames due, a `SenseRequest` whose frames are
        `mask_dropouts(sensor_frames(suite, request.inputs), request.perception_off)` on the
        returned suite (a forked copy of it: its random stream continues there, this process's
        copy is never sampled again). None (nothing changes) when the suite needs this process
        (raycast LiDAR: PyBullet queries)."""
        if not self.sensors.portable:
            return None
        self._sense_elsewhere = True
        return self.sensors

    def sense_ahead(self) -> SenseInputs | None:
        """After `end_tick`: the next tick's sample inputs as they stand now, if that tick has
        frames due and they are sampled elsewhere (None otherwise). Events and MAVLink commands at
        the next `begin_tick` may still change them (a release, a hook-up): the request it returns
        is the one that counts (`sim.sensors.suite.same_inputs` tells whether a sample taken ahead
        on these stands). Its truth is the next `begin_tick`'s too if nothing changes the world
        before it (`World.version`): read it, do not write into it."""
        if not self._sense_elsewhere or self._tick % self.sensor_every != 0:
            return None
        truth = self.world.state()
        self._ahead_truth = (self.world.version, truth)
        return self._sense_inputs(truth)

    # ------------------------------------------------------------------ readout
    def truth(self) -> WorldState:
        """Ground truth now (a fresh snapshot)."""
        return self.world.state()

    def event_log(self) -> list[EventRecord]:
        """The mission events as applied and the gripper actions seen on MAVLink, in order."""
        return list(self.events.log)

    def collision_log(self, limit: int = MAX_COLLISIONS_LOGGED) -> list[EventRecord]:
        """The first `limit` counted contacts as event records."""
        return collision_records(self.world, limit)

    def status(self) -> SwarmStatus:
        bank = self.world.autopilot
        return SwarmStatus(t_s=self.world.t_s, truth=self.world.state(),
                           armed=np.zeros(self.n, bool) if bank is None else np.array(bank.armed, dtype=bool),
                           link_stats=[ep.stats for ep in self.endpoints], collisions=int(self.world.collisions),
                           collision_events=list(self.world.collision_events))

    def close(self) -> None:
        """Endpoints (their transports) and the world."""
        try:
            for ep in self.endpoints:
                ep.close()
        finally:
            self.world.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _autopilot(world: World):
    if world.autopilot is None:
        raise RuntimeError("this world has no autopilot (sim.autopilot.bank): nothing to talk MAVLink to")
    return world.autopilot


def _sensors(mission: Mission, world: World, seed: int) -> SensorSuite:
    suite = SensorSuite(mission, sensor_rng(seed))
    if mission.sensors.mode == "raycast":
        suite.attach_bullet(world.client, world.robot_ids)
    return suite

