"""One robot's flight stack: mission phases, perception -> outer loop -> acceleration setpoints.

The agent flies only through its `AutopilotLink` (telemetry in ENU, non-blocking commands) and
its own sensor frames; it never talks to other robots. What the swarm shares is the mission
file and the GNSS clock (`link.gnss_time_s`): the reference q_0(t) is recomputed on every robot
from those two (flightstack/control/reference.py).

Phases (flightstack/phases.py): INIT -> ARMING -> TAKEOFF (AUTO.TAKEOFF to just below the
taut-cable altitude) -> OFFBOARD_START (setpoint stream, then OFFBOARD) -> TRANSPORT (the
outer loop at every step) -> RELEASE (gripper over MAVLink, at the release goal or on this
robot's release event) -> CLEAR (position setpoints away from the payload and up) ->
HOLD_CLEAR (final release: wait for the land goal / end of goals) -> LAND -> DONE.
Joining (a robot whose cable starts unhooked, told `join`): it flies in on its bearing to a
hook-up point where its cable reaches with 10 % to spare, holds there (position setpoints)
until its hook's switch reports the cable on, then runs the outer loop and takes its share.
Reactions: its own vehicle falling (estimated descent faster than
`controller.fall_release_speed_m_s` for FALL_DETECT_S while hooked on: motors or autopilot failed)
-> the gripper opens at once (RELEASE), so the robot does not hang on the payload and drag
the others down - the formation then re-forms as after an unplug; no heartbeat for HEARTBEAT_TIMEOUT_S -> LINK_LOST (stop streaming: our own state
is stale, the autopilot's offboard-loss failsafe takes over); the autopilot leaving OFFBOARD
by itself -> FAILSAFE (not fought; re-entered only with `controller.offboard_reentry`; an
autopilot LAND is followed).
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from flightstack.control import design_for, make_controller, make_reference
from flightstack.control.dissipative import resolve_gains
from flightstack.link.base import AutopilotLink, PendingCommand
from protocol.messages import SensorFrame
from flightstack.phases import AgentStatus, Phase
from mission.schema import Mission

HEARTBEAT_TIMEOUT_S = 3.0      # PX4 heartbeats at 1 Hz
RETRY_S = 1.0                  # re-send a rejected / unanswered command
STREAM_BEFORE_OFFBOARD_S = 0.5  # PX4 wants a running setpoint stream before OFFBOARD
OFFBOARD_RETRY_S = 2.0
TAKEOFF_TOL_M = 0.3
TAKEOFF_TIMEOUT_S = 25.0
CLEAR_SPEED_M_S = 1.5
CLEAR_MARGIN_M = 3.0           # beyond the perception range when leaving mid-flight
FINAL_CLEAR_OUT_M = 3.0
CLEAR_CLIMB_M = 2.0
JOIN_REACH = 0.9               # a joining robot comes within this share of its cable length
FALL_DETECT_S = 0.2            # sustained descent faster than fall_release_speed_m_s -> release
AIRBORNE = (Phase.OFFBOARD_START, Phase.TRANSPORT, Phase.RELEASE, Phase.CLEAR, Phase.HOLD_CLEAR)


def _yaw_enu(q_wxyz) -> float:
    w, x, y, z = (float(v) for v in q_wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _default_perception(mission: Mission, robot: int):
    from flightstack.perception import Perception
    return Perception.for_robot(mission, robot)


class Agent:
    def __init__(self, mission: Mission, robot: int, link: AutopilotLink, perception=None):
        self.mission, self.robot, self.i, self.link = mission, robot, robot - 1, link
        self.ctrl = make_controller(mission, robot)
        self.ref = make_reference(mission, robot)
        self.design = design_for(mission, resolve_gains(mission, robot))
        self.perception = perception if perception is not None else _default_perception(mission, robot)
        self.epoch_s = mission.controller.epoch_unix_s
        d, i = self.design, self.i
        self.slot_offset_m = np.array([d.radius_m[i] * math.cos(d.azimuth_rad[i]),
                                       d.radius_m[i] * math.sin(d.azimuth_rad[i]),
                                       d.robot_altitude_above_payload_m(i)])
        z_pay = max(mission.payload.start_m[2], d.half_height_m)
        self.takeoff_alt_m = float(z_pay + self.slot_offset_m[2] - mission.controller.takeoff_slack_m)
        self.range_m = mission.robot(robot).perception_range_m or mission.sensors.lidar_range_m
        self.status = AgentStatus(robot=robot, attached=mission.robot(robot).attached)
        self.phase = Phase.INIT
        self._phase_t = 0.0
        self._cmd: Optional[PendingCommand] = None
        self._cmd_t = -1e9
        self._stream_t0: Optional[float] = None
        self._release_requested = False
        self._released = False
        self._release_mid_flight = False
        self._resume_phase = Phase.TRANSPORT
        self._seen_offboard = False
        self._yaw = None
        self._frame_since_step = False
        self._perc = None
        self._clear_from = self._clear_to = None
        self._now = 0.0
        self._falling_since: Optional[float] = None
        self._joining = False
        self._ref_now = None                      # the reference step() sampled this tick

    def close(self) -> None:
        """Closes the autopilot link."""
        self.link.close()

    # -- inputs --------------------------------------------------------------------------
    def on_sensors(self, frame: SensorFrame) -> None:
        tel = self.link.telemetry
        if not np.all(np.isfinite(tel.position_m)):
            return
        try:
            self._perc = self.perception.update(frame, tel.position_m, tel.velocity_m_s)
            self._frame_since_step = True
        except (ValueError, FloatingPointError) as err:       # a bad frame is dropped, not fatal
            self._note(f"sensor frame dropped: {err}")

    def on_event(self, event) -> bool:
        """A mission event for this robot. release: we open the gripper over MAVLink (True)."""
        if getattr(event, "robot", None) != self.robot:
            return False
        if event.type == "release":
            self._release_requested = True
            self._note("release event")
            return True
        if event.type == "join":
            if self.status.attached and not self._released:
                return False                           # already carrying: nothing to join
            self._joining, self._released = True, False
            self._note("join: flying in to hook up")
            return True
        return False

    # -- helpers -------------------------------------------------------------------------
    def _note(self, text: str) -> None:
        self.status.events.append((self._now, text))
        if len(self.status.events) > 200:
            del self.status.events[:100]

    def _set_phase(self, phase: Phase, now_s: float) -> None:
        if phase != self.phase:
            self._note(f"{self.phase.value} -> {phase.value}")
            self.phase, self._phase_t = phase, now_s
            self._cmd, self._cmd_t = None, -1e9
            self.status.phase = phase

    def _command(self, now_s: float, send, retry_s: float = RETRY_S) -> Optional[PendingCommand]:
        """Send a command once; again after retry_s if it was rejected or timed out."""
        c = self._cmd
        if c is None or ((c.done and not c.ok) and now_s - self._cmd_t >= retry_s) \
                or (not c.done and now_s - self._cmd_t >= 3 * retry_s + 1.0):
            self._cmd, self._cmd_t = send(now_s), now_s
        return self._cmd

    def _mission_time(self, now_s: float) -> float:
        return self.link.gnss_time_s(now_s) - self.epoch_s

    def _observation(self, now_s: float, t_mission: float):
        tel = self.link.telemetry
        if self._perc is None or not self._frame_since_step:
            # sensor frames are stamped in mission time (simulator: sim time = GNSS - epoch)
            t_p = t_mission if t_mission == t_mission else now_s
            self._perc = self.perception.update(None, tel.position_m, tel.velocity_m_s, t_s=t_p)
        self._frame_since_step = False
        obs = self._perc.observation(tel.position_m, tel.velocity_m_s)
        obs.t_s = t_mission
        obs.attached = bool(obs.attached and not self._released)
        return obs

    def _fly_law(self, now_s: float, t_mission: float) -> None:
        ref = self._ref_now                     # sampled by step() at this mission time (read-only)
        if ref is None or ref.t_s != t_mission:
            ref = self.ref.sample(t_mission)
        obs = self._observation(now_s, t_mission)
        out = self.ctrl.compute(obs, ref)
        a = np.asarray(out.acceleration_m_s2, dtype=float)
        if np.all(np.isfinite(a)):
            self.link.send_setpoint(now_s, acceleration_m_s2=a, yaw_rad=self._yaw)
        st = self.status
        st.a_cmd_m_s2, st.virtual_node_m = a, out.virtual_node_m
        st.tension_n = float(out.terms.get("tension_n", np.nan))
        st.tension_nominal_n = float(out.terms.get("tension_nominal_n", np.nan))
        st.saturated = bool(out.terms.get("saturated", False))
        st.attached = obs.attached

    def _start_clear(self, now_s: float) -> None:
        tel = self.link.telemetry
        p = np.asarray(tel.position_m, dtype=float)
        pay = self._perc.payload_position_m if self._perc is not None else None
        centre = np.asarray(pay if pay is not None else self.ref.payload_ref_m, dtype=float)
        out = p[:2] - centre[:2]
        norm = float(np.linalg.norm(out))
        out = out / norm if norm > 1e-3 else np.array([math.cos(self.design.azimuth_rad[self.i]),
                                                       math.sin(self.design.azimuth_rad[self.i])])
        dist = (self.range_m + CLEAR_MARGIN_M) if self._release_mid_flight else FINAL_CLEAR_OUT_M
        self._clear_from = p.copy()
        self._clear_to = np.array([*(p[:2] + dist * out), p[2] + CLEAR_CLIMB_M])
        self._note(f"flying clear to {np.round(self._clear_to, 2).tolist()}")

    def _fly_clear(self, now_s: float) -> bool:
        """Position setpoints along a ramp to the clear point; True once there."""
        span = self._clear_to - self._clear_from
        dist = float(np.linalg.norm(span))
        dur = max(dist / CLEAR_SPEED_M_S, 1e-3)
        s = min(1.0, (now_s - self._phase_t) / dur)
        sp = self._clear_from + s * span
        vel = span / dur if s < 1.0 else np.zeros(3)
        self.link.send_setpoint(now_s, position_m=sp, velocity_m_s=vel, yaw_rad=self._yaw)
        here = np.asarray(self.link.telemetry.position_m, dtype=float)
        return s >= 1.0 and float(np.linalg.norm(here - self._clear_to)) < 0.5

    # -- the step ------------------------------------------------------------------------
    def step(self, now_s: float) -> None:
        self._now = now_s
        link = self.link
        link.poll(now_s)
        tel = link.telemetry
        t_m = self._mission_time(now_s)
        st = self.status
        st.t_mission_s, st.mode = t_m, tel.mode
        hb_ok = link.heartbeat_age_s(now_s) < HEARTBEAT_TIMEOUT_S
        ph = self.phase
        self._ref_now = None
        if t_m == t_m:
            self._ref_now = ref = self.ref.sample(t_m)
            st.reference, st.payload_ref_m = ref, ref.payload_ref_m
            st.position_ref_m = ref.payload_ref_m + self.slot_offset_m
            st.goal = self.ref.status.kind

        if ph in (Phase.TRANSPORT, Phase.FAILSAFE) and self._falling(now_s, tel):
            self._note(f"own vehicle falling at {-float(tel.velocity_m_s[2]):.1f} m/s: releasing the cable")
            self._release_requested = True
            self._release_mid_flight = True
            self._set_phase(Phase.RELEASE, now_s)
            return
        if ph in AIRBORNE and not hb_ok:
            self._resume_phase = ph
            self._set_phase(Phase.LINK_LOST, now_s)
            return
        if ph == Phase.INIT:
            ready = hb_ok and np.all(np.isfinite(tel.position_m)) and t_m == t_m
            if ready and tel.armed and tel.landed == "IN_AIR":      # restarted in the air
                self._yaw = _yaw_enu(tel.quaternion_wxyz)
                self._set_phase(Phase.OFFBOARD_START, now_s)
            elif ready and tel.armable:
                self._set_phase(Phase.ARMING, now_s)
        elif ph == Phase.ARMING:
            if tel.armed:
                self._yaw = _yaw_enu(tel.quaternion_wxyz)
                self._set_phase(Phase.TAKEOFF, now_s)
            else:
                self._command(now_s, lambda t: link.command_arm(t, True))
        elif ph == Phase.TAKEOFF:
            self._command(now_s, lambda t: link.command_takeoff(t, self.takeoff_alt_m))
            up = abs(float(tel.position_m[2]) - self.takeoff_alt_m) < TAKEOFF_TOL_M
            if (up and tel.mode != "TAKEOFF") or (up and now_s - self._phase_t > TAKEOFF_TIMEOUT_S):
                self._set_phase(Phase.OFFBOARD_START, now_s)
            elif not tel.armed and now_s - self._phase_t > 2.0:
                self._set_phase(Phase.ARMING, now_s)                  # auto-disarmed: start over
        elif ph == Phase.OFFBOARD_START:
            self._fly_law(now_s, t_m)
            if tel.mode == "OFFBOARD":
                if hasattr(self.ctrl, "reset"):
                    self.ctrl.reset()
                self._seen_offboard = True
                self._set_phase(Phase.TRANSPORT, now_s)
            elif now_s - self._phase_t >= STREAM_BEFORE_OFFBOARD_S:
                self._command(now_s, link.command_offboard, OFFBOARD_RETRY_S)
        elif ph == Phase.TRANSPORT:
            self._transport(now_s, t_m)
        elif ph == Phase.RELEASE:
            self._fly_law(now_s, t_m)
            c = self._command(now_s, lambda t: link.command_gripper(t, True))
            if (c is not None and c.ok) or now_s - self._phase_t > 1.0:
                self._released = True
                st.attached = False
                self._start_clear(now_s)
                self._set_phase(Phase.CLEAR, now_s)
        elif ph == Phase.CLEAR:
            if self._check_mode(now_s):
                return
            if self._fly_clear(now_s) or now_s - self._phase_t > 60.0:
                nxt = Phase.LAND if self._release_mid_flight else Phase.HOLD_CLEAR
                self._set_phase(nxt, now_s)
        elif ph == Phase.HOLD_CLEAR:
            if self._check_mode(now_s):
                return
            self.link.send_setpoint(now_s, position_m=self._clear_to, yaw_rad=self._yaw)
            if self.ref.status.land_reached or self.ref.status.kind == "done":
                self._set_phase(Phase.LAND, now_s)
        elif ph == Phase.LAND:
            if tel.mode != "LAND":
                self._command(now_s, link.command_land)
            if not tel.armed or tel.landed == "ON_GROUND":
                self._set_phase(Phase.DONE, now_s)
        elif ph == Phase.FAILSAFE:
            self._failsafe(now_s, t_m, hb_ok)
        elif ph == Phase.LINK_LOST:
            if hb_ok:
                self._note("heartbeat back")
                if tel.mode == "OFFBOARD":
                    self._set_phase(self._resume_phase, now_s)
                else:
                    self._set_phase(Phase.FAILSAFE, now_s)

    def _falling(self, now_s: float, tel) -> bool:
        """Still hooked on and sinking faster than fall_release_speed_m_s for FALL_DETECT_S
        (the robot's own estimate: a healthy formation never descends at that speed)."""
        v_fall = self.mission.controller.fall_release_speed_m_s
        if v_fall is None or self._released or not np.isfinite(tel.velocity_m_s[2]):
            self._falling_since = None
            return False
        if float(tel.velocity_m_s[2]) < -v_fall:
            if self._falling_since is None:
                self._falling_since = now_s
            return now_s - self._falling_since >= FALL_DETECT_S
        self._falling_since = None
        return False

    def _check_mode(self, now_s: float) -> bool:
        """The autopilot left OFFBOARD by itself: go to FAILSAFE (True)."""
        if self._seen_offboard and self.link.telemetry.mode != "OFFBOARD":
            self._resume_phase = self.phase
            self._note(f"autopilot switched to {self.link.telemetry.mode}")
            self._set_phase(Phase.FAILSAFE, now_s)
            return True
        return False

    def _hookup_point(self) -> np.ndarray:
        """Where a joining robot waits to be hooked: on its bearing from the payload, low enough
        that its cable reaches with 10 % to spare (JOIN_REACH), at most 0.7 L out."""
        tel = self.link.telemetry
        here = np.asarray(tel.position_m, dtype=float)
        pay = self._perc.payload_position_m if self._perc is not None else None
        pay = np.asarray(pay if pay is not None else self.ref.payload_ref_m, dtype=float)
        length = self.mission.robot(self.robot).cable_length_m
        out = here[:2] - pay[:2]
        norm = float(np.linalg.norm(out))
        out = out / norm if norm > 1e-3 else np.array([math.cos(self.design.azimuth_rad[self.i]),
                                                       math.sin(self.design.azimuth_rad[self.i])])
        r = min(float(self.design.radius_m[self.i]), 0.7 * length)
        dz = math.sqrt(max((JOIN_REACH * length) ** 2 - r * r, 0.0))
        z = pay[2] + self.design.half_height_m + dz + self.design.hook_below_m
        return np.array([*(pay[:2] + r * out), z])

    def _transport(self, now_s: float, t_m: float) -> None:
        if self._check_mode(now_s):
            return
        if self._joining:
            obs = self._observation(now_s, t_m)
            if obs.attached:                            # the hook's switch: cable on
                self._joining = False
                self.status.attached = True
                if hasattr(self.ctrl, "reset"):
                    self.ctrl.reset()
                self._note("joined: cable hooked")
            else:
                self.link.send_setpoint(now_s, position_m=self._hookup_point(), yaw_rad=self._yaw)
                return
        self._fly_law(now_s, t_m)
        rs = self.ref.status
        attached = not self._released
        if attached and (self._release_requested or rs.release_reached):
            self._release_mid_flight = not rs.release_reached
            self._set_phase(Phase.RELEASE, now_s)
        elif rs.land_reached:
            self._set_phase(Phase.LAND, now_s)

    def _failsafe(self, now_s: float, t_m: float, hb_ok: bool) -> None:
        tel = self.link.telemetry
        if tel.mode == "LAND" or not tel.armed:
            self._set_phase(Phase.LAND, now_s)
            return
        if tel.mode == "OFFBOARD" and hb_ok:
            self._note("re-entered OFFBOARD")
            nxt = self._resume_phase if self._resume_phase != Phase.CLEAR else Phase.HOLD_CLEAR
            if nxt == Phase.TRANSPORT and hasattr(self.ctrl, "reset"):
                self.ctrl.reset()
            self._set_phase(nxt, now_s)
            return
        if not (self.mission.controller.offboard_reentry and hb_ok and tel.mode in ("HOLD", "POSCTL")):
            return
        if self._resume_phase in (Phase.TRANSPORT, Phase.OFFBOARD_START):
            self._fly_law(now_s, t_m)
        elif self._clear_to is not None:
            self.link.send_setpoint(now_s, position_m=self._clear_to, yaw_rad=self._yaw)
        if now_s - self._phase_t >= STREAM_BEFORE_OFFBOARD_S:
            self._command(now_s, self.link.command_offboard, OFFBOARD_RETRY_S)
