"""Px4Swarm: the vehicle side of a flight with real PX4 autopilots (the `VehicleSide` of
sim/swarm.py), for `swarmlift fly --autopilot px4`.

The same tick as SimulatedSwarm.lockstep: `begin_tick(tell)` fires the mission's events,
snapshots the truth and samples the sensor frames; `end_tick()` runs one control period as
lockstep PX4 steps (Px4Bridge.step: sensors -> PX4 -> motors -> physics, one autopilot period
each). Robot i + 1's flight stack talks to its own PX4 over UDP: `companion_transport(i)` is a
socket bound on the port PX4 sends its offboard link to (14540+N) and sending to PX4's (14580+N),
behind a LinkGate (mission link losses cut it) and a GnssClockTransport (PX4's SYSTEM_TIME
carries the simulated GNSS clock, as the model's does). Until each PX4 echoes it, the swarm sends
it SET_GPS_GLOBAL_ORIGIN = the mission's home (every 0.5 s of simulated time, on that link), so
PX4's local NED frame is the mission's ENU frame as with the model (otherwise EKF2 puts its origin
where the robot booted and the stacks' positions are off by the robot's start offset). PX4 v1.12 has no
MAVLink gripper: a GripperTap on each link (sim/px4/gripper.py) opens the world's hook when the
stack sends MAV_CMD_DO_GRIPPER (a release event the stack accepts is still forced open after
RELEASE_GRACE_S if the hook stayed closed, sim/swarm_events.py).
"""
from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
from pymavlink.dialects.v20 import common as M

from mission.schema import Mission
from protocol.transport import ByteTransport
from sim.mavlink.transport import UdpTransport
from sim.px4.barrier import TimesyncBarrier, sync_all
from sim.px4.bridge import BootReport
from sim.px4.gnss_clock import GnssClockTransport
from sim.px4.gripper import GripperTap
from sim.px4.session import Px4Sim
from sim.sensors import SensorSuite
from sim.state import WorldState
from sim.swarm import (MAX_COLLISIONS_LOGGED, SwarmStatus, SwarmTick, collision_records, mavlink_sysid,
                       sensor_rng)
from sim.swarm_events import DatagramLinkGate, EventRecord, MissionEvents, Tell, nobody_listens


ORIGIN_RETRY_S = 0.5
ORIGIN_SENDER_SYSID = 254      # the simulator's setup messages (not a robot's id)
BARRIER_TIMEOUT_S = 2.0        # wall time a tick's TIMESYNC barrier waits for PX4 before it gives up
# Streams a stack's INIT phase waits on (mission clock, health, landed state), asked at the control
# rate during the boot: their phase against the flight's t = 0 is then within one control tick,
# where PX4's default 1 Hz left it anywhere in a second. (HEARTBEAT would belong here, but PX4
# v1.12 answers SET_MESSAGE_INTERVAL for it with MAV_RESULT_FAILED: it stays at 1 Hz.)
BOOT_STREAMS = (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)


class Px4Swarm:
    """See the module docstring. `Px4Swarm(mission, seed, px4=DIR | None, gui=False)`.
    `boot`: PX4 boots with the world frozen until every instance has the mission's EKF origin and
    a home (Px4Sim.boot), so the flight's t = 0 finds every PX4 ready to arm; `barrier`: a
    TIMESYNC round trip per tick and link after the stacks' writes (sim/px4/barrier.py; off by
    default: it halved the real-time factor of 3 instances and no gain in reproducibility was
    measured, docs/PX4.md "Determinism"); `quiescence`: after the stacks' writes and after every
    step's answer, wait until every PX4 thread sleeps and its sockets are drained (sim/px4/quiescence.py); `quiescence_flight`:
    what of it stays after the boot (`FLIGHT_MODES` there); `set_origin=False`: the swarm never sends
    SET_GPS_GLOBAL_ORIGIN (each EKF2 keeps the origin of its first fix, as on real hardware; the boot
    waits for any origin), for flight stacks that set it themselves (`controller.ekf_origin: set`)."""

    def __init__(self, mission: Mission, seed: int | None = None, *, px4: str | os.PathLike | None = None,
                 gui: bool = False, ulog_dir=None, boot: bool = True, barrier: bool = False,
                 quiescence: bool = False, quiescence_flight: str = "full", set_origin: bool = True):
        self.mission = mission
        self.set_origin = bool(set_origin)
        self.n = mission.robot_count
        self.seed = mission.seed if seed is None else int(seed)
        self.px4 = Px4Sim(mission, self.seed, px4=px4, gui=gui,
                          sysids=[mavlink_sysid(k) for k in range(1, self.n + 1)], ulog_dir=ulog_dir,
                          quiescence=quiescence, quiescence_flight=quiescence_flight)
        self._udp: list[UdpTransport] = []
        try:
            self.world = self.px4.world
            for local, remote in zip(self.px4.offboard_ports, self.px4.offboard_px4_ports):
                self._udp.append(UdpTransport(local, remote, name="offboard"))
            self._barriers = [TimesyncBarrier(u) for u in self._udp]
            self.barrier = bool(barrier)
            self._clock = [GnssClockTransport(b, lambda: self.world.t_s) for b in self._barriers]
            self._taps = [GripperTap(c, mavlink_sysid(i + 1), lambda rel, i=i: self.events.gripper(i, rel))
                          for i, c in enumerate(self._clock)]
            self.gates = [DatagramLinkGate(t) for t in self._taps]
            h = mission.home
            self._origin = (int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)), int(round(h.alt_m * 1000)))
            self._origin_mav = [M.MAVLink(None, srcSystem=ORIGIN_SENDER_SYSID, srcComponent=M.MAV_COMP_ID_MISSIONPLANNER)
                                for _ in self._udp]
            self._next_origin_t = 0.0
            self.events = MissionEvents(mission.events, self.world, self.gates)
            self.sensors = SensorSuite(mission, sensor_rng(self.seed))
            if mission.sensors.mode == "raycast":
                self.sensors.attach_bullet(self.world.client, self.world.robot_ids)
            ctrl_hz = mission.controller.control_rate_hz
            ap = self.px4.bridge.steps_per_tick
            self.steps_per_tick = max(ap, ap * round(mission.physics_rate_hz / ctrl_hz / ap))
            self.sensor_every = max(1, round(ctrl_hz / (mission.sensors.rate_hz or ctrl_hz)))
            self.boot_report: BootReport | None = None
            if boot:
                self._boot_calls = 0
                self.boot_report = self.px4.boot(self._boot_ready, missing=self._boot_missing)
                for c in self._clock:            # boot telemetry: no stack is listening yet
                    c.read_datagrams()
                self._next_origin_t = ORIGIN_RETRY_S
        except BaseException:
            self.close()
            raise
        self._tick = 0

    @property
    def t_s(self) -> float:
        return self.world.t_s

    @property
    def tick_s(self) -> float:
        return self.steps_per_tick * self.world.dt_s

    def companion_transport(self, i: int) -> ByteTransport:
        """Robot i + 1's UDP link to its PX4's offboard port (through the mission's link gate)."""
        return self.gates[i]

    def begin_tick(self, tell: Tell = nobody_listens) -> SwarmTick:
        t = self.world.t_s
        if t >= self._next_origin_t:
            self._next_origin_t = t + ORIGIN_RETRY_S
            self._set_origin()
        self.events.update(t, tell)
        truth = self.world.state()
        frames = None
        if self._tick % self.sensor_every == 0:
            frames = self.sensors.sample(truth, None)
            off = self.events.perception_off
            if any(off):
                frames = [replace(fr, lidar=None, payload=None) if off[i] else fr for i, fr in enumerate(frames)]
        self._tick += 1
        return SwarmTick(t, truth, frames)

    def origin_set(self) -> list[bool]:
        """Per robot: its PX4 reported the mission's home as its EKF origin."""
        return [c.origin_e7() == self._origin for c in self._clock]

    def _boot_ready(self) -> bool:
        """Px4Sim.boot's readiness, once per boot step after every PX4 answered: every PX4 has
        echoed the mission's home as its EKF origin and sent a HOME_POSITION. Every
        ORIGIN_RETRY_S of boot time it (re)sends the origin, asks for the home position and
        for BOOT_STREAMS at the control rate."""
        for c in self._clock:
            c.read_datagrams()
        every = max(1, round(ORIGIN_RETRY_S / self.px4.bridge.tick_s))
        if self._boot_calls % every == 0:
            self._set_origin()
            iv_us = 1e6 / self.mission.controller.control_rate_hz
            for i, (u, mav) in enumerate(zip(self._udp, self._origin_mav)):
                for msg_id in BOOT_STREAMS:
                    u.write(M.MAVLink_command_long_message(mavlink_sysid(i + 1), 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                           msg_id, iv_us, 0, 0, 0, 0, 0).pack(mav))
            for i, (u, c, mav) in enumerate(zip(self._udp, self._clock, self._origin_mav)):
                if not c.home_seen():
                    u.write(M.MAVLink_command_long_message(
                        mavlink_sysid(i + 1), 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_HOME_POSITION,
                        0, 0, 0, 0, 0, 0).pack(mav))
        self._boot_calls += 1
        origins = self.origin_set() if self.set_origin else [c.origin_e7() is not None for c in self._clock]
        return all(origins) and all(c.home_seen() for c in self._clock)

    def _boot_missing(self) -> str:
        """What `_boot_ready` still lacks, robot by robot (boot_missing)."""
        return boot_missing([f"robot {i + 1} (instance {n})" for i, n in enumerate(self.px4.instance_numbers)],
                            [u.rx_datagrams > 0 for u in self._udp], [c.origin_e7() for c in self._clock],
                            [c.home_seen() for c in self._clock], self._origin if self.set_origin else None)

    def _set_origin(self) -> None:
        """SET_GPS_GLOBAL_ORIGIN (the mission's home) on each link whose PX4 has not echoed it,
        from the stack's own UDP socket (PX4 keeps its link partner); with `set_origin=False` only
        the GPS_GLOBAL_ORIGIN stream, while a PX4 has reported none."""
        lat, lon, alt = self._origin
        for i, (u, c, mav) in enumerate(zip(self._udp, self._clock, self._origin_mav)):
            if (c.origin_e7() != self._origin) if self.set_origin else (c.origin_e7() is None):
                if self.set_origin:
                    u.write(M.MAVLink_set_gps_global_origin_message(mavlink_sysid(i + 1), lat, lon, alt, 0).pack(mav))
                u.write(M.MAVLink_command_long_message(mavlink_sysid(i + 1), 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                       M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 1e6, 0, 0, 0, 0, 0).pack(mav))

    def end_tick(self) -> None:
        if self.barrier:
            sync_all(self._barriers, BARRIER_TIMEOUT_S, [f"robot {i + 1}'s PX4 (instance {n})" for i, n in
                                                         enumerate(self.px4.instance_numbers)], self.world.t_s)
        self.px4.quiesce()             # the stacks' writes are read inside PX4 before its clock moves
        self.px4.step(self.steps_per_tick // self.px4.bridge.steps_per_tick)

    def truth(self) -> WorldState:
        return self.world.state()

    def event_log(self) -> list[EventRecord]:
        return list(self.events.log)

    def collision_log(self, limit: int = MAX_COLLISIONS_LOGGED) -> list[EventRecord]:
        return collision_records(self.world, limit)

    def status(self) -> SwarmStatus:
        return SwarmStatus(t_s=self.world.t_s, truth=self.world.state(), armed=np.array(self.px4.bridge.armed),
                           link_stats=[], collisions=int(self.world.collisions),
                           collision_events=list(self.world.collision_events))

    def close(self) -> None:
        try:
            for u in self._udp:
                u.close()
        finally:
            self.px4.close()


def boot_missing(names: list[str], heard: list[bool], origins: list[tuple[int, int, int] | None],
                 homes: list[bool], origin: tuple[int, int, int] | None) -> str:
    """The boot's readiness failure in words, per robot that is not ready (`names[i]`): no MAVLink
    on its offboard link at all (`heard`), no GPS_GLOBAL_ORIGIN or one that is not the mission's
    `origin` (lat, lon 1e-7 deg, alt mm; None: any origin will do), no HOME_POSITION (`homes`)."""
    parts = []
    for name, got_any, o, home in zip(names, heard, origins, homes):
        if not got_any:
            parts.append(f"{name}: no MAVLink on its offboard link")
            continue
        what = []
        if o is None:
            what.append("no EKF origin (GPS_GLOBAL_ORIGIN)")
        elif origin is not None and o != origin:
            what.append(f"EKF origin {o} is not the mission's {origin}")
        if not home:
            what.append("no home (HOME_POSITION)")
        if what:
            parts.append(f"{name}: " + ", ".join(what))
    return "; ".join(parts) if parts else "every robot has its origin and home"

