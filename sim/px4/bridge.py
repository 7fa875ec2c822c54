"""The world as PX4's simulator: the simulator side of PX4's simulator MAVLink API, lockstep.

One `SimLink` per PX4 instance: we listen on TCP 4560+N, PX4 connects (it is the client). Per
lockstep step (one autopilot period of the World, 4 ms at 250 Hz) `Px4Bridge.step()`:
  1. sends every instance HIL_SENSOR stamped with the world's time (PX4's clock in lockstep),
     HIL_STATE_QUATERNION (ground truth) when PX4 asked for it;
  2. waits for each instance's HIL_ACTUATOR_CONTROLS stamped with that time (PX4 ran its
     lockstep modules for the step) - before an instance's first answer (PX4 still booting)
     it waits at most one step of wall time, so boot runs at about real time;
     `boot()` runs that start-up on PX4's clock alone, the world frozen, before the flight;
     then HIL_GPS of the same state when due (GNSS rate): after the answer, so PX4 has it
     before the next step's IMU sample (`_send_gps`);
  3. applies the motor outputs (PX4 motor order mapped onto the world's rotors) and steps the
     world by one autopilot period.
`quiesce` (a no-op unless set, e.g. `Quiescence.wait`) runs after each step's answer, before the
motors are read (and, in `boot`, before `ready()`); `quiesce_start` once in `boot`, before the first
HIL_SENSOR.
PX4's MAV_CMD_SET_MESSAGE_INTERVAL is answered with a COMMAND_ACK and obeyed.
"""
from __future__ import annotations

import select
import socket
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as M

from protocol.frames import quat_enu_flu_to_ned_frd_floats

from sim.px4.hil import EARTH_RADIUS_M, FIELDS_IMU_MAG_BARO, GpsSample, HilSensors, SensorSample, rotor_map
from sim.px4.runtime import SIM_TCP_BASE
from sim.world import World

GPS_RATE_HZ = 10.0
REPLY_TIMEOUT_S = 30.0     # wall time PX4 may take for one lockstep step before we call it dead (10 s: starved
                           # nice-10 PX4s at load 30-40 went silent for 10 s twice in 14 flights)
EPH_CM = 30                # what HIL_GPS reports as accuracy: a good RTK-less fix


class Px4LinkError(RuntimeError):
    """PX4 did not connect or stopped answering."""


@dataclass
class LinkStats:
    sent_sensor: int = 0
    sent_gps: int = 0
    sent_state: int = 0
    actuator_msgs: int = 0
    boot_steps_unanswered: int = 0       # steps sent before PX4's first actuator answer
    first_answer_us: int = -1            # PX4 time of the first actuator answer
    intervals_us: dict = field(default_factory=dict)   # msg id -> interval PX4 asked for


@dataclass(frozen=True)
class BootReport:
    """What `Px4Bridge.boot` took, in PX4 time (us) and steps."""
    steps: int                       # boot steps sent (world frozen)
    ready_us: int                    # PX4 time at which every instance was up and ready() held
    first_answer_us: list[int]       # per instance: PX4 time of its first actuator answer
    unanswered: list[int]            # per instance: boot steps it did not answer (still starting)


class SimLink:
    """The TCP link to one PX4 instance (PX4 connects to our listening socket)."""

    def __init__(self, instance: int, host: str = "127.0.0.1"):
        self.instance = int(instance)
        self.port = SIM_TCP_BASE + self.instance
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._srv.bind((host, self.port))
            self._srv.listen(1)
        except BaseException:
            self._srv.close()
            raise
        self.sock: socket.socket | None = None
        self.mav = M.MAVLink(None, srcSystem=self.instance + 1, srcComponent=M.MAV_COMP_ID_USER1)
        self.mav.robust_parsing = True
        self.stats = LinkStats()
        self.controls = np.zeros(16)
        self.actuator_time_us = -1
        self.armed = False
        self.answered = False            # PX4 has sent at least one HIL_ACTUATOR_CONTROLS
        self.heartbeat = False

    def accept(self, timeout_s: float, alive=lambda: True) -> None:
        """Wait (wall clock) for PX4 to connect; Px4LinkError after timeout_s or if not alive()."""
        end = time.monotonic() + timeout_s
        self._srv.settimeout(0.1)
        while True:
            try:
                conn, _ = self._srv.accept()
                break
            except socket.timeout:
                if not alive():
                    raise Px4LinkError(f"PX4 instance {self.instance} exited before connecting to TCP {self.port}")
                if time.monotonic() > end:
                    raise Px4LinkError(f"PX4 instance {self.instance} did not connect to TCP {self.port} "
                                       f"within {timeout_s:.0f} s")
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        self.sock = conn
        self._srv.close()

    def send(self, msg) -> None:
        data = msg.pack(self.mav)
        self.sock.setblocking(True)
        try:
            self.sock.sendall(data)
        except OSError as err:              # BrokenPipe / ConnectionReset: PX4 is gone
            raise Px4LinkError(f"PX4 instance {self.instance}: simulator link on TCP {self.port} closed "
                               f"({err.strerror or err})") from None
        finally:
            self.sock.setblocking(False)

    def send_sensor(self, t_us: int, s: SensorSample, i: int) -> None:
        a, g, m = s.accel_frd[i], s.gyro_frd[i], s.mag_frd[i]
        self.send(M.MAVLink_hil_sensor_message(
            t_us, float(a[0]), float(a[1]), float(a[2]), float(g[0]), float(g[1]), float(g[2]),
            float(m[0]), float(m[1]), float(m[2]), float(s.abs_pressure_hpa[i]), 0.0,
            float(s.pressure_alt_m[i]), float(s.temperature_c[i]), FIELDS_IMU_MAG_BARO, 0))
        self.stats.sent_sensor += 1

    def send_gps(self, t_us: int, gp: GpsSample, i: int) -> None:
        v = gp.vel_ned_cm_s[i]
        self.send(M.MAVLink_hil_gps_message(
            t_us, 3, int(gp.lat_e7[i]), int(gp.lon_e7[i]), int(gp.alt_mm[i]), EPH_CM, EPH_CM,
            int(gp.ground_speed_cm_s[i]), int(v[0]), int(v[1]), int(v[2]), int(gp.cog_cdeg[i]), 12, 0, 0))
        self.stats.sent_gps += 1

    def pump(self) -> None:
        """Read and handle whatever PX4 sent (non-blocking)."""
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as err:
                raise Px4LinkError(f"PX4 instance {self.instance}: simulator link lost ({err})") from err
            if not data:
                raise Px4LinkError(f"PX4 instance {self.instance} closed the simulator link")
            for msg in self.mav.parse_buffer(data) or ():
                self._handle(msg)

    def _handle(self, msg) -> None:
        mid = msg.get_msgId()
        if mid == M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
            self.controls = np.asarray(msg.controls, dtype=float)
            self.actuator_time_us = int(msg.time_usec)
            self.armed = bool(msg.mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            if not self.answered:
                self.stats.first_answer_us = self.actuator_time_us
            self.answered = True
            self.stats.actuator_msgs += 1
        elif mid == M.MAVLINK_MSG_ID_COMMAND_LONG and msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.stats.intervals_us[int(msg.param1)] = float(msg.param2)
            self.send(M.MAVLink_command_ack_message(msg.command, M.MAV_RESULT_ACCEPTED, 0, 0,
                                                    msg.get_srcSystem(), msg.get_srcComponent()))
        elif mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            self.heartbeat = True

    def close(self) -> None:
        for s in (self.sock, self._srv):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        self.sock = None


class Px4Bridge:
    """A World (autopilot=None: motors come from PX4) and one SimLink per robot, in lockstep.
    `links[i]` belongs to robot i + 1; the caller connects them (`SimLink.accept`)."""

    def __init__(self, world: World, links: list[SimLink], sensors: HilSensors,
                 gps_rate_hz: float = GPS_RATE_HZ, reply_timeout_s: float = REPLY_TIMEOUT_S,
                 alive=lambda: True):
        if world.autopilot is not None:
            raise ValueError("a PX4 bridge needs World(..., autopilot=None): PX4 is the autopilot")
        if len(links) != world.n:
            raise ValueError(f"{world.n} robots need {world.n} PX4 links, got {len(links)}")
        self.world, self.links, self.sensors = world, links, sensors
        self.steps_per_tick = world.ap_every
        self.tick_s = world.ap_every * world.dt_s
        self.gps_every = max(1, round(1.0 / (gps_rate_hz * self.tick_s)))
        self.reply_timeout_s = float(reply_timeout_s)
        self.alive = alive
        self.map = rotor_map(world.airframe.rotor_positions_m(), world.airframe.rotor_spin_dirs())
        self._k = 0
        self._cmd = np.zeros((world.n, 4))
        self.last_sensors: SensorSample | None = None
        self.offset_us = 0                       # PX4's clock minus the world's (the boot's length)
        self.boot_report: BootReport | None = None
        self.quiesce: Callable[[], None] = lambda: None   # after each step's answer (sim/px4/quiescence.py)
        self.quiesce_start: Callable[[], None] = lambda: None   # in boot(), before PX4's clock starts
        if world.t_s == 0.0:
            world.step(self.steps_per_tick)      # PX4's clock starts at the first step, never at 0

    @property
    def tick_us(self) -> int:
        return int(round(self.tick_s * 1e6))

    @property
    def t_us(self) -> int:
        """PX4's clock (HIL_SENSOR stamp) at the world's present time."""
        return self.offset_us + int(round(self.world.t_s * 1e6))

    def boot(self, sensors: HilSensors, ready: Callable[[], bool], *, settle_steps: int,
             max_steps: int, missing: Callable[[], str] | None = None) -> "BootReport":
        """Run PX4's clock with the world frozen until every instance answers, `ready()` holds and
        `settle_steps` more steps have passed; afterwards PX4's clock is the world's + `offset_us`.

        Every boot step sends `sensors` (their own noise generator) of the frozen pose at rest and
        HIL_GPS at the GNSS rate; the world does not step and no RNG stream of the flight is
        drawn from, so how many steps PX4's start-up takes (wall time, load) does not change the
        world's flight. Px4LinkError after `max_steps` steps without readiness, naming the instances
        that never answered or, when all did, what `missing()` says `ready()` still lacks."""
        if self._k or self.offset_us:
            raise RuntimeError("boot() must come before the first step()")
        now = self.world.state()        # at rest in its start pose (not the first step's contact transient)
        zero = np.zeros_like(now.robot_vel_m_s)
        truth = replace(now, robot_vel_m_s=zero, robot_omega_rad_s=zero, robot_accel_m_s2=zero)
        t_us, k, after_ready = self.t_us, 0, -1
        self.quiesce_start()            # rcS has run as far as it can before PX4's clock starts
        while True:
            s = sensors.sensors(truth)
            gps = sensors.gps(truth) if k % self.gps_every == 0 else None
            for i, ln in enumerate(self.links):
                ln.send_sensor(t_us, s, i)
                self._maybe_state(ln, i, truth, t_us, k)
            self._await(t_us)
            self._send_gps(t_us, gps)
            self.quiesce()              # PX4 has sent all it will at t_us before ready() reads it
            for ln in self.links:
                ln.pump()
            k += 1
            if after_ready < 0 and all(ln.answered for ln in self.links) and ready():
                after_ready = 0
            elif after_ready >= 0:
                after_ready += 1
            if after_ready >= settle_steps:
                break
            if k >= max_steps:
                silent = [ln.instance for ln in self.links if not ln.answered]
                lacking = missing() if missing is not None else "ready() does not hold"
                raise Px4LinkError(f"PX4 not ready after {k} boot steps ({k * self.tick_s:.1f} s of PX4 time): "
                                   + (f"instances {silent} never answered a sensor step" if silent else
                                      f"every instance answers, but {lacking}"))
            t_us += self.tick_us
        self.offset_us = t_us + self.tick_us - int(round(self.world.t_s * 1e6))
        self.boot_report = BootReport(steps=k, ready_us=t_us - settle_steps * self.tick_us,
                                      first_answer_us=[ln.stats.first_answer_us for ln in self.links],
                                      unanswered=[ln.stats.boot_steps_unanswered for ln in self.links])
        return self.boot_report

    def step(self) -> None:
        """One lockstep step: sensors out, actuators in, physics."""
        truth = self.world.state()
        t_us = self.t_us
        s = self.last_sensors = self.sensors.sensors(truth)
        gps = self.sensors.gps(truth) if self._k % self.gps_every == 0 else None
        for i, ln in enumerate(self.links):
            ln.send_sensor(t_us, s, i)
            self._maybe_state(ln, i, truth, t_us, self._k)
        self._await(t_us)
        self._send_gps(t_us, gps)
        self.quiesce()                  # the motors are PX4's last output at t_us, not its first
        for i, ln in enumerate(self.links):
            ln.pump()
            self._cmd[i] = ln.controls[self.map]
        self.world.set_motor_commands(self._cmd)
        self.world.step(self.steps_per_tick)
        self._k += 1

    def _send_gps(self, t_us: int, gps: GpsSample | None) -> None:
        """HIL_GPS of the state at t_us, sent after PX4 answered t_us: PX4's simulator module sets
        its clock on HIL_SENSOR and publishes each HIL_GPS as it parses it, stamped with its clock;
        a HIL_GPS behind the HIL_SENSOR of its step reached EKF2 in that step or the next as wall
        timing fell (EKF2 started fusing GPS 0.1 s earlier or later, the boot's length and the flight
        changed). Sent here, it is stamped t_us and is in before the next step's IMU sample, which EKF2
        runs on."""
        if gps is None:
            return
        for i, ln in enumerate(self.links):
            ln.send_gps(t_us, gps, i)

    def _maybe_state(self, ln: SimLink, i: int, truth, t_us: int, k: int) -> None:
        """HIL_STATE_QUATERNION (ground truth for PX4's logs) at the interval PX4 asked for (step k)."""
        iv = ln.stats.intervals_us.get(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)
        if not iv or iv <= 0:
            return
        every = max(1, round(iv * 1e-6 / self.tick_s))
        if k % every:
            return
        x, y, z, w = truth.robot_quat_xyzw[i]
        q = quat_enu_flu_to_ned_frd_floats(float(w), float(x), float(y), float(z))
        om = truth.robot_omega_rad_s[i]
        v = truth.robot_vel_m_s[i]
        p = truth.robot_pos_m[i]
        home = self.sensors.home
        lat = home.lat_deg + np.degrees(p[1] / EARTH_RADIUS_M)
        lon = home.lon_deg + np.degrees(p[0] / (EARTH_RADIUS_M * np.cos(np.radians(home.lat_deg))))
        ln.send(M.MAVLink_hil_state_quaternion_message(
            t_us, [float(c) for c in q], float(om[0]), float(-om[1]), float(-om[2]),
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((home.alt_m + p[2]) * 1000)),
            int(round(v[1] * 100)), int(round(v[0] * 100)), int(round(-v[2] * 100)), 0, 0, 0, 0, 0))
        ln.stats.sent_state += 1

    def _await(self, t_us: int) -> None:
        """Until every link has answered t_us (booting links: at most one step of wall time)."""
        waiting = {ln for ln in self.links}
        booting = not all(ln.answered for ln in self.links)
        end = time.monotonic() + (self.tick_s if booting else self.reply_timeout_s)
        while waiting:
            for ln in list(waiting):
                ln.pump()
                if ln.actuator_time_us >= t_us:
                    waiting.discard(ln)
            if not waiting:
                return
            left = end - time.monotonic()
            if left <= 0:
                if booting:
                    for ln in waiting:
                        ln.stats.boot_steps_unanswered += 1
                    return
                if not self.alive():
                    raise Px4LinkError("a PX4 instance exited")
                raise Px4LinkError(f"PX4 instances {sorted(ln.instance for ln in waiting)} did not answer "
                                   f"the sensor step at t={t_us} us within {self.reply_timeout_s:.0f} s")
            select.select([ln.sock for ln in waiting], [], [], min(left, 0.5))

    @property
    def armed(self) -> np.ndarray:
        return np.array([ln.armed for ln in self.links], dtype=bool)

    def close(self) -> None:
        for ln in self.links:
            ln.close()
