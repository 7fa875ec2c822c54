"""One robot's flight stack: mission phases, perception -> outer loop -> acceleration setpoints.

The agent flies only through its `AutopilotLink` (telemetry in ENU, non-blocking commands) and
its own sensor frames; it never talks to other robots. What the swarm shares is the mission
file and the GNSS clock (`link.gnss_time_s`): the reference q_0(t) is recomputed on every robot
from those two (flightstack/control/reference.py). Everything the stack derives from the mission
is in its `RobotPlan` (flightstack/plan.py), built once here.

Per tick: `on_sensors(frame)` only keeps the newest frame; `step(now_s)` polls the link, then
perceives (the newest frame placed with this tick's own state; coasting to now when no frame
came), builds the controller's observation once, samples the reference, then runs the phase
machine.

Phases (flightstack/phases.py): INIT (with `controller.ekf_origin` check/set: until the autopilot's EKF origin is
the mission home, flightstack/origin.py) -> ARMING -> TAKEOFF (AUTO.TAKEOFF to just below the
taut-cable altitude; with `controller.takeoff.hold_position` the stack's own OFFBOARD take-off
`SlotTakeoff`, which hands over straight to TRANSPORT) -> OFFBOARD_START (setpoint stream, then OFFBOARD) -> TRANSPORT (the
outer loop at every step) -> RELEASE (gripper over MAVLink, at the release goal or on this
robot's release event) -> CLEAR (`FlyClear`: away from the payload and up) -> HOLD_CLEAR
(final release: wait for the land goal / end of goals) -> LAND -> DONE.
Joining (a robot whose cable starts unhooked, told `join`): in TRANSPORT it holds the `HookUp`
point until its hook's switch reports the cable on, then runs the outer loop and takes its share.
Reactions: `FallReaction` (own vehicle sinking too fast while hooked on; with
`controller.fall_release_thrust_share` not while it is upright with its own thrust on) -> RELEASE
at once, so the robot does not drag the others down; no heartbeat for HEARTBEAT_TIMEOUT_S -> LINK_LOST (stop
streaming: our own state is stale, the autopilot's offboard-loss failsafe takes over); the
autopilot leaving OFFBOARD by itself -> FAILSAFE (not fought; re-entered only with
`controller.offboard_reentry`; an autopilot LAND is followed). Manoeuvres: flightstack/manoeuvres.py.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable, Optional, Protocol

import numpy as np

from flightstack.control import make_controller, make_reference
from flightstack.latency import DelayPredictor
from flightstack.control.types import Observation, ReferenceSample, all_finite
from flightstack.link.base import AutopilotLink, LinkTelemetry, PendingCommand
from flightstack.manoeuvres import FallReaction, FlyClear, HookUp, Setpoint, SlotTakeoff, tilt_deg
from flightstack.origin import OriginGate
from flightstack.phases import AgentStatus, Phase
from flightstack.plan import RobotPlan, build_plan
from flightstack.reference_centring import DeliveryCentring
from mission.schema import Event, JoinEvent, Mission, ReleaseEvent
from protocol.messages import SensorFrame

if TYPE_CHECKING:      # the perception package is imported when the default one is built
    from flightstack.perception.facade import PerceptionOutput

HEARTBEAT_TIMEOUT_S = 3.0      # PX4 heartbeats at 1 Hz
RETRY_S = 1.0                  # re-send a rejected / unanswered command
STREAM_BEFORE_OFFBOARD_S = 0.5  # PX4 wants a running setpoint stream before OFFBOARD
OFFBOARD_RETRY_S = 2.0
OFFBOARD_LOSS_S = 1.0          # offboard_reentry_fast: PX4's COM_OF_LOSS_T (default): a longer own-state gap means it holds
STATE_FRESH_S = 0.25           # ... and an own state younger than this means the link is back
FAST_STREAM_S = 0.1            # ... the setpoints streamed before OFFBOARD is commanded (PX4 v1.12: one fresh setpoint)
FAST_RETRY_S = 0.3             # ... a rejected command again after this long
TAKEOFF_TOL_M = 0.3
AIRBORNE_CLIMB_M = 0.25        # SlotTakeoff's fast climb goes at least twice this high
TAKEOFF_TIMEOUT_S = 25.0
REARM_AFTER_S = 2.0            # disarmed this long into TAKEOFF: arm again
GRIPPER_WAIT_S = 1.0           # RELEASE: go on after this long without the gripper's ack
CLEAR_TIMEOUT_S = 60.0
FOREIGN_CHECK_S = 1.0          # how often the link's foreign command sources are looked at
MAX_EVENTS = 200               # status.events keeps the newest half once it grows past this
OWN_CABLE_LIFT_MAX_M = 1.5     # own_cable_slot: the measured slot shift is clipped to this either way
OWN_CABLE_RATE_M_S = 0.3       # ... and handed to the outer loop at most this fast (no step in the slot)
CENTRING_STATE_AGE_S = 0.5     # delivery centring integrates only on an own state younger than this
AIRBORNE = (Phase.OFFBOARD_START, Phase.TRANSPORT, Phase.RELEASE, Phase.CLEAR, Phase.HOLD_CLEAR)


class PerceptionLike(Protocol):
    """What the agent needs of its perception (flightstack.perception.Perception)."""

    def update(self, frame: Optional[SensorFrame], own_position_m, own_velocity_m_s=None,
               t_s: Optional[float] = None) -> "PerceptionOutput": ...


def _yaw_enu(q_wxyz) -> float:
    w, x, y, z = (float(v) for v in q_wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _default_perception(mission: Mission, robot: int) -> PerceptionLike:
    from flightstack.perception import Perception
    return Perception.for_robot(mission, robot)


class Agent:
    """Robot `robot`'s (1-based) flight stack behind `link`."""

    def __init__(self, mission: Mission, robot: int, link: AutopilotLink, *,
                 perception: Optional[PerceptionLike] = None):
        self.plan: RobotPlan = build_plan(mission, robot)      # from the robot's view: no truth
        self.link = link
        self.ctrl = make_controller(self.plan)
        self.ref = make_reference(self.plan)
        self.perception = perception if perception is not None else _default_perception(self.plan.mission, robot)
        self.status = AgentStatus(robot=robot, attached=self.plan.attached_at_start)
        self._hookup = HookUp(self.plan)
        c, i = self.plan.mission.controller, self.plan.index
        self._fall = FallReaction(self.plan.fall_release_speed_m_s, tilt_deg=self.plan.fall_release_tilt_deg,
                                  thrust_share=c.fall_release_thrust_share, mass_kg=float(self.plan.design.mass_kg[i]),
                                  gravity_m_s2=self.plan.mission.world.gravity_m_s2)
        self._fall_kept = False                           # fall_release_thrust_share: the descent was last kept
        self._origin = OriginGate(self.plan.mission)      # controller.ekf_origin: INIT's origin check
        self._delay = DelayPredictor(1.0 / self.plan.control_rate_hz)
        dc = self.plan.mission.controller.delivery       # controller.delivery: the own reference's trim
        self._centring = DeliveryCentring(dc) if dc.centre_tau_s is not None else None
        self._clear: Optional[FlyClear] = None
        self._slot: Optional[SlotTakeoff] = None          # controller.takeoff.hold_position: this take-off
        self._slot_stage = "climb"
        self._slot_lifted = False                           # the paced lift's lift-off was noted
        self._phase_t = 0.0
        self._cmd: Optional[PendingCommand] = None
        self._cmd_t = -1e9
        self._release_requested = False
        self._released = False
        self._release_mid_flight = False
        self._cable_lift_pending = False                 # own_cable_slot: not measured yet
        self._cable_lift_target_m = 0.0                  # ... the measured shift
        self._cable_lift_m = 0.0                         # ... the shift handed over so far (rate-limited)
        self._resume_phase = Phase.TRANSPORT
        self._seen_offboard = False
        self._state_gap = False          # offboard_reentry_fast: the own state has been older than OFFBOARD_LOSS_S
        self._fast_t: Optional[float] = None   # ... when the fast re-entry began (None: none under way)
        self._resume_t = -1.0                  # offboard_reentry_warm: the FAILSAFE the law was last resumed in (its start)
        self._stale_t: Optional[float] = None  # ... since when the own state is stale (None: fresh)
        self._joining = False
        self._yaw: Optional[float] = None
        self._now = 0.0
        self._foreign_check_s = -float("inf")
        self._foreign_seen: set[tuple[int, int]] = set()
        self._frame: Optional[SensorFrame] = None        # newest frame since the last step
        self._perc: Optional["PerceptionOutput"] = None    # the latest perception output
        self._obs: Optional[Observation] = None          # this tick's observation (None: no own state)
        self._ref_now: Optional[ReferenceSample] = None  # this tick's reference sample

    @property
    def phase(self) -> Phase:
        return self.status.phase

    # -- inputs --------------------------------------------------------------------------
    def on_sensors(self, frame: SensorFrame) -> None:
        """Keep the newest frame; the next step() perceives with it."""
        self._frame = frame

    def on_event(self, event: "Event") -> bool:
        """A mission event (mission.schema.Event). True when this stack acts on it: a release
        for this robot (it opens the gripper over MAVLink) or a join while not carrying."""
        if isinstance(event, ReleaseEvent) and event.robot == self.plan.robot:
            self._release_requested = True
            self._note("release event")
            return True
        if isinstance(event, JoinEvent) and event.robot == self.plan.robot:
            if self.status.attached and not self._released:
                return False                           # already carrying: nothing to join
            self._joining, self._released = True, False
            self._note("join: flying in to hook up")
            return True
        return False

    def close(self) -> None:
        """Close the autopilot link."""
        self.link.close()

    # -- the step ------------------------------------------------------------------------
    def step(self, now_s: float) -> None:
        """One control tick: poll the link, perceive, sample the reference, run the phases."""
        self._now = now_s
        self.link.poll(now_s)
        tel = self.link.telemetry
        t_m = self.link.gnss_time_s(now_s) - self.plan.epoch_unix_s
        st = self.status
        st.t_mission_s, st.mode = t_m, tel.mode
        self._perceive(now_s, t_m, tel)
        delay = self._slot.reference_delay_s(t_m) if self._slot is not None else 0.0   # paced lift: own re-timing
        self._ref_now = ref = self.ref.sample(t_m - delay)   # a NaN clock leaves the reference where it is
        if self._centring is not None and t_m == t_m:
            self._ref_now = self._centred(now_s, ref)
        if t_m == t_m:
            st.reference, st.payload_ref_m = ref, ref.payload_ref_m
            st.position_ref_m = ref.payload_ref_m + self.plan.slot_offset_m
            st.goal = self.ref.status.kind
        self._watch_foreign_sources(now_s)
        self._decide(now_s, t_m, tel)

    def _centred(self, now_s: float, ref: ReferenceSample) -> ReferenceSample:
        """`controller.delivery`: the reference the outer loop flies, trimmed onto the own perceived
        payload (flightstack/reference_centring.py); it integrates only while this robot carries in
        TRANSPORT on a fresh own state. The status keeps the planned reference."""
        obs = self._obs
        age = self.link.state_age_s(now_s)
        carrying = (self.phase == Phase.TRANSPORT and obs is not None and obs.attached and not self._joining
                    and not (age > CENTRING_STATE_AGE_S))     # NaN age (a link without stamps): fresh
        pay = obs.payload_position_m if obs is not None else None
        return self._centring.update(ref, self.ref.status.kind, pay, carrying)

    def _watch_foreign_sources(self, now_s: float) -> None:
        """Warn (a status event) once per source when another MAVLink source commands our
        vehicle (PX4 lets anyone command: the link reports what it saw, checked once a second)."""
        if now_s < self._foreign_check_s:
            return
        self._foreign_check_s = now_s + FOREIGN_CHECK_S
        for src in self.link.foreign_sources():
            key = (src.sysid, src.compid)
            if key not in self._foreign_seen:
                self._foreign_seen.add(key)
                self._note(f"warning: MAVLink source {src.sysid}/{src.compid} is commanding this vehicle "
                           f"({src.evidence})")

    def _perceive(self, now_s: float, t_m: float, tel: LinkTelemetry) -> None:
        """Fold the newest frame (or coast to now) with this tick's own state; build the
        observation the outer loop and the phase machine use this tick."""
        frame, self._frame = self._frame, None
        pos, vel = tel.position_m, tel.velocity_m_s
        if not all_finite(pos):                       # cannot place returns without our position
            self._obs = None
            return
        rtt = self.link.round_trip_s()
        self._delay.observe(now_s, self.link.state_age_s(now_s), vel, rtt)
        h = self._delay.horizon_s(rtt)
        if h > 0.0 and all_finite(vel):               # a slow link: our state as it will be when the setpoint acts
            pos, vel = self._delay.predict(now_s, h, pos, vel)
        perc = None
        if frame is not None:
            try:
                perc = self.perception.update(frame, pos, vel)
            except (ValueError, FloatingPointError) as err:   # a bad frame is dropped, not fatal
                self._note(f"sensor frame dropped: {err}")
        if perc is None:
            # sensor frames are stamped in mission time (simulator: sim time = GNSS - epoch)
            perc = self.perception.update(None, pos, vel, t_s=t_m if t_m == t_m else now_s)
        self._perc = perc
        self.status.neighbours_seen = len(perc.neighbours)
        obs = perc.observation(pos, vel)
        obs.t_s = t_m
        obs.attached = bool(obs.attached and not self._released)
        self._obs = obs

    def _decide(self, now_s: float, t_m: float, tel: LinkTelemetry) -> None:
        ph = self.phase
        hb_ok = self.link.heartbeat_age_s(now_s) < HEARTBEAT_TIMEOUT_S
        if ph in (Phase.TRANSPORT, Phase.FAILSAFE) and self._fall_triggered(now_s, tel):
            self._note(f"own vehicle falling at {-float(tel.velocity_m_s[2]):.1f} m/s"
                       f"{f', tilted {tilt_deg(tel.quaternion_wxyz):.0f} deg' if self._fall.tilt_deg is not None else ''}: releasing the cable")
            self._release_requested = True
            self._release_mid_flight = True
            self._set_phase(Phase.RELEASE, now_s)
            return
        if self.plan.offboard_reentry_warm:
            self._watch_own_state(now_s)
        if self.plan.offboard_reentry_fast and self._link_back(now_s, ph):
            return
        if ph in AIRBORNE and not hb_ok:
            self._resume_phase = ph
            self._set_phase(Phase.LINK_LOST, now_s)
            return
        _PHASES[ph](self, now_s, t_m, tel, hb_ok)

    def _watch_own_state(self, now_s: float) -> None:
        """`offboard_reentry_warm`: the own state going stale (older than STATE_FRESH_S) tells the
        outer loop to keep its slow integrals (`OuterLoop.hold_begins`: from here it runs on a
        predicted own state); back within OFFBOARD_LOSS_S, no hold can have followed (`hold_cancel`)."""
        age = self.link.state_age_s(now_s)
        if age != age:
            return
        if age > STATE_FRESH_S:
            if self._stale_t is None:
                self._stale_t = now_s
                self.ctrl.hold_begins()
        elif self._stale_t is not None:
            if now_s - self._stale_t + STATE_FRESH_S < OFFBOARD_LOSS_S:
                self.ctrl.hold_cancel()
            self._stale_t = None

    def _link_back(self, now_s: float, ph: Phase) -> bool:
        """`offboard_reentry_fast`: the own state comes back after a gap longer than PX4's
        COM_OF_LOSS_T while carrying (TRANSPORT, or LINK_LOST from it): no setpoint reached the
        autopilot either, so it holds; go to FAILSAFE and re-enter at once (True), without waiting
        for a heartbeat to report the mode."""
        age = self.link.state_age_s(now_s)
        if age != age:                                   # a link without stamps: not available
            return False
        if age > OFFBOARD_LOSS_S:
            self._state_gap = True
            return False
        if not (self._state_gap and age < STATE_FRESH_S):
            return False
        self._state_gap = False
        carrying = ph == Phase.TRANSPORT or (ph == Phase.LINK_LOST and self._resume_phase == Phase.TRANSPORT)
        if not carrying:
            return False
        self._resume_phase = Phase.TRANSPORT
        self._fast_t = now_s
        self._note("own state back after a gap: re-entering OFFBOARD at once")
        self._set_phase(Phase.FAILSAFE, now_s)
        return True

    def _fall_triggered(self, now_s: float, tel: LinkTelemetry) -> bool:
        """FallReaction on this tick's own state; with fall_release_thrust_share its thrust
        estimate is fed the own IMU (an all-zero vector: no HIGHRES_IMU yet) and load cell, and a
        kept descent is noted once per episode."""
        fall = self._fall
        need_tilt = fall.tilt_deg is not None or fall.thrust_share is not None
        tilt = tilt_deg(tel.quaternion_wxyz) if need_tilt else math.nan
        if fall.thrust_share is not None:
            acc = tel.acceleration_m_s2
            obs = self._obs
            force = obs.cable_force_n if (obs is not None and obs.attached) else None
            f_z = float(force[2]) if force is not None else (0.0 if obs is not None and not obs.attached else math.nan)
            a_z = float(acc[2]) if np.any(acc != 0.0) else math.nan
            fall.thrust_estimate(now_s, a_z, f_z)
        fired = fall.triggered(now_s, tel.velocity_m_s[2], hooked=not self._released, tilt_deg=tilt)
        if fall.kept and not self._fall_kept:
            self._note(f"own vehicle sinking at {-float(tel.velocity_m_s[2]):.1f} m/s, upright (tilt {tilt:.0f} deg) "
                       f"with its thrust on ({fall.thrust_n:.0f} N): keeping the cable")
        self._fall_kept = fall.kept
        return fired

    # -- phases --------------------------------------------------------------------------
    def _init(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        ready = hb_ok and all_finite(tel.position_m) and t_m == t_m
        if ready and tel.armed and tel.landed == "IN_AIR":      # restarted in the air
            self._yaw = _yaw_enu(tel.quaternion_wxyz)
            self._set_phase(Phase.OFFBOARD_START, now_s)
        elif self._origin_ready(now_s, hb_ok) and ready and tel.armable:   # the origin asked while the rest comes up
            self._set_phase(Phase.ARMING, now_s)

    def _origin_ready(self, now_s: float, hb_ok: bool) -> bool:
        """The EKF-origin gate (flightstack/origin.py; True at once with ekf_origin off); its
        state changes go to the status events."""
        gate = self._origin
        ok = gate.update(now_s, self.link) if hb_ok else gate.mode == "off"
        self.status.ekf_origin_offset_m = gate.offset_m
        text = gate.take_change()
        if text is not None:
            self._note(text)
        return ok

    def _arming(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        if tel.armed:
            self._yaw = _yaw_enu(tel.quaternion_wxyz)
            self._slot = self._slot_takeoff(tel) if self.plan.mission.controller.takeoff.hold_position else None
            self._set_phase(Phase.TAKEOFF, now_s)
        else:
            self._command(now_s, lambda t: self.link.command_arm(t, True))

    def _slot_takeoff(self, tel: LinkTelemetry) -> SlotTakeoff:
        """The OFFBOARD take-off over where the robot was armed (its own estimate). With a
        pretension: climb fast to where the shortest cable of the search range would be taut,
        search up to where the longest would be (the plan's nominal cable and design radius)."""
        c, p = self.plan.mission.controller, self.plan
        tk = c.takeoff
        if tk.pretension_fraction is None or not p.attached_at_start:
            return SlotTakeoff(tk, tel.position_m, p.takeoff_alt_m, p.takeoff_alt_m, None, c.transport_start_s,
                               1.0 / p.control_rate_hz)
        d, r = p.design, p.design_radius_m
        base = p.takeoff_alt_m + c.takeoff_slack_m - p.slot_offset_m[2] + d.half_height_m + d.hook_below_m

        def taut_alt(share: float) -> float:
            return base + math.sqrt(max((share * p.cable_length_m) ** 2 - r * r, 0.0))
        lo, hi = tk.pretension_cable_range
        climb = max(taut_alt(lo) - c.takeoff_slack_m, float(tel.position_m[2]) + 2 * AIRBORNE_CLIMB_M)
        planned = p.nominal_tension_at(c.transport_start_s)
        return SlotTakeoff(tk, tel.position_m, climb, taut_alt(hi), tk.pretension_fraction * planned,
                           c.transport_start_s, 1.0 / p.control_rate_hz, planned_n=planned)

    def _own_cable_lift(self, now_s: float) -> None:
        """own_cable_slot, from the hand-over on: the first tick the own cable is taut (load cell
        at least the pretension) its length is measured as the distance from the own hook to the
        payload hook (perceived payload, the design's hook at its top centre); the slot's target
        shift is that cable's drop on the design radius minus the design drop v_i (clipped), handed
        to the outer loop at OWN_CABLE_RATE_M_S. Slack or payload unseen: not yet (nominal slot)."""
        if self._cable_lift_pending and self._measure_cable():
            self._cable_lift_pending = False
        if self._cable_lift_m != self._cable_lift_target_m:
            step = OWN_CABLE_RATE_M_S / self.plan.control_rate_hz
            err = self._cable_lift_target_m - self._cable_lift_m
            self._cable_lift_m = self._cable_lift_target_m if abs(err) <= step else self._cable_lift_m + math.copysign(step, err)
            self.ctrl.set_cable_lift(self._cable_lift_m)

    def _measure_cable(self) -> bool:
        """One try of _own_cable_lift's measurement; True when it was made."""
        obs, p = self._obs, self.plan
        if obs is None or obs.payload_position_m is None or obs.cable_force_n is None \
                or self._slot is None or self._slot.pretension_n is None or not obs.attached:
            return False
        if not (float(np.linalg.norm(obs.cable_force_n)) >= self._slot.pretension_n):
            return False
        d, i = p.design, p.index
        hook = np.asarray(obs.position_m, dtype=float) - [0.0, 0.0, d.hook_below_m]
        anchor = np.asarray(obs.payload_position_m, dtype=float) + [0.0, 0.0, d.half_height_m]
        length = float(np.linalg.norm(hook - anchor))
        r = float(d.radius_m[i])
        drop = math.sqrt(max(length * length - r * r, 0.0))
        lift = min(max(drop - float(d.vertical_m[i]), -OWN_CABLE_LIFT_MAX_M), OWN_CABLE_LIFT_MAX_M)
        self._cable_lift_target_m = lift
        self._note(f"own cable: {length:.2f} m measured, slot {lift:+.2f} m from the nominal")
        return True

    def _slot_setpoint(self, t_m: float, tel: LinkTelemetry) -> Setpoint:
        obs, ref = self._obs, self._ref_now
        force = obs.cable_force_n if obs is not None else None
        tension = float(np.linalg.norm(force)) if force is not None else float("nan")
        ref_z = float(ref.payload_ref_m[2]) if (ref is not None and t_m == t_m) else float("nan")
        ff = None
        if force is not None and all_finite(force):             # the cable's pull on this robot, cancelled
            p = self.plan
            m, g = float(p.design.mass_kg[p.index]), p.mission.world.gravity_m_s2   # own m_i (counterweight in)
            ff = -np.asarray(force, dtype=float)[:2] / (m + max(-float(force[2]), 0.0) / g)
        pay = self._perc.payload_position_m if self._perc is not None else None
        pay_z = float(pay[2]) if pay is not None else float("nan")
        ref_vz = float(ref.q0_vel_m_s[2]) if ref is not None else 0.0
        return self._slot.setpoint(t_m, tel.position_m, tension, ref_z, engaged=tel.mode == "OFFBOARD",
                                   cable_ff_m_s2=ff, payload_z_m=pay_z, payload_ref_vz_m_s=ref_vz,
                                   vz_m_s=float(tel.velocity_m_s[2]))

    def _takeoff_hold(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        """TAKEOFF with hold_position: stream the `SlotTakeoff` setpoint, engage OFFBOARD on the
        ground, hand over to the outer loop when it is done."""
        if self._left_offboard(now_s):
            return
        self._send(now_s, self._slot_setpoint(t_m, tel))
        if tel.mode == "OFFBOARD":
            self._seen_offboard = True
            if self._slot.stage != self._slot_stage:
                self._note(f"take-off {self._slot_stage} -> {self._slot.stage} at z {float(tel.position_m[2]):.2f} m")
                self._slot_stage = self._slot.stage
            if self._slot.lifted and not self._slot_lifted:
                self._slot_lifted = True
                self._note(f"payload off the ground: reference re-timed by {self._slot.reference_delay_s(t_m):.2f} s")
            if self._slot.done:
                self._note(f"take-off done at z {float(tel.position_m[2]):.2f} m: outer loop")
                self._cable_lift_pending = self.plan.mission.controller.takeoff.own_cable_slot
                self._warm_law()
                self._set_phase(Phase.TRANSPORT, now_s)
            elif (self._slot.stage == "climb" and now_s - self._phase_t > TAKEOFF_TIMEOUT_S
                  and float(tel.position_m[2]) > float(self._slot.armed_m[2]) + AIRBORNE_CLIMB_M):
                # a climb that stalls (thrust, a platform start) must not keep the robot in TAKEOFF
                self._note(f"take-off climb not done after {TAKEOFF_TIMEOUT_S:.0f} s at z "
                           f"{float(tel.position_m[2]):.2f} m: outer loop")
                self._reset_law()
                self._set_phase(Phase.TRANSPORT, now_s)
        elif not tel.armed and now_s - self._phase_t > REARM_AFTER_S:
            self._set_phase(Phase.ARMING, now_s)
        elif now_s - self._phase_t >= STREAM_BEFORE_OFFBOARD_S:
            self._command(now_s, self.link.command_offboard, OFFBOARD_RETRY_S)

    def _takeoff(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        if self._slot is not None:
            self._takeoff_hold(now_s, t_m, tel, hb_ok)
            return
        alt = self.plan.takeoff_alt_m
        self._command(now_s, lambda t: self.link.command_takeoff(t, alt))
        up = abs(float(tel.position_m[2]) - alt) < TAKEOFF_TOL_M
        if (up and tel.mode != "TAKEOFF") or (up and now_s - self._phase_t > TAKEOFF_TIMEOUT_S):
            self._set_phase(Phase.OFFBOARD_START, now_s)
        elif not tel.armed and now_s - self._phase_t > REARM_AFTER_S:
            self._set_phase(Phase.ARMING, now_s)                  # auto-disarmed: start over

    def _offboard_start(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        self._fly_law(now_s)
        if tel.mode == "OFFBOARD":
            self._reset_law()
            self._seen_offboard = True
            self._set_phase(Phase.TRANSPORT, now_s)
        elif now_s - self._phase_t >= STREAM_BEFORE_OFFBOARD_S:
            self._command(now_s, self.link.command_offboard, OFFBOARD_RETRY_S)

    def _transport(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        if self._left_offboard(now_s):
            return
        if self._joining:
            obs = self._obs
            if obs is not None and obs.attached:           # the hook's switch: cable on
                self._joining = False
                self.status.attached = True
                self._reset_law()
                self._note("joined: cable hooked")
            else:
                self._send(now_s, self._hookup.setpoint(tel.position_m, self._payload_estimate_m()))
                return
        if self._cable_lift_pending or self._cable_lift_m != self._cable_lift_target_m:
            self._own_cable_lift(now_s)
        self._fly_law(now_s)
        rs = self.ref.status
        if not self._released and (self._release_requested or rs.release_reached):
            self._release_mid_flight = not rs.release_reached
            self._set_phase(Phase.RELEASE, now_s)
        elif rs.land_reached:
            self._set_phase(Phase.LAND, now_s)

    def _release(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        self._fly_law(now_s)
        c = self._command(now_s, lambda t: self.link.command_gripper(t, True))
        if (c is not None and c.ok) or now_s - self._phase_t > GRIPPER_WAIT_S:
            self._released = True
            self.status.attached = False
            self._clear = FlyClear.away_from(self.plan, tel.position_m, self._payload_estimate_m(),
                                             mid_flight=self._release_mid_flight, t0_s=now_s)
            self._note(f"flying clear to {np.round(self._clear.target_m, 2).tolist()}")
            self._set_phase(Phase.CLEAR, now_s)

    def _clearing(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        if self._left_offboard(now_s):
            return
        self._send(now_s, self._clear.setpoint(now_s))
        if self._clear.arrived(now_s, tel.position_m) or now_s - self._phase_t > CLEAR_TIMEOUT_S:
            self._set_phase(Phase.LAND if self._release_mid_flight else Phase.HOLD_CLEAR, now_s)

    def _hold_clear(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        if self._left_offboard(now_s):
            return
        self._send(now_s, self._clear.hold())
        if self.ref.status.land_reached or self.ref.status.kind == "done":
            self._set_phase(Phase.LAND, now_s)

    def _land(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        if tel.mode != "LAND":
            self._command(now_s, self.link.command_land)
        if not tel.armed or tel.landed == "ON_GROUND":
            self._set_phase(Phase.DONE, now_s)

    def _done(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        pass

    def _failsafe(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        if tel.mode == "LAND" or not tel.armed:
            self._set_phase(Phase.LAND, now_s)
            return
        fast = self._fast_t is not None
        # the mode is reported by heartbeats (1 Hz): during a fast re-entry only one sent after it began counts
        mode_known = hb_ok and (not fast or tel.heartbeat_t_s >= self._fast_t)
        if tel.mode == "OFFBOARD" and mode_known:
            self._note("re-entered OFFBOARD")
            self._fast_t = None
            nxt = self._resume_phase if self._resume_phase != Phase.CLEAR else Phase.HOLD_CLEAR
            if nxt == Phase.TRANSPORT and not self.plan.offboard_reentry_warm:
                self._reset_law()
            self._set_phase(nxt, now_s)
            return
        if fast and not mode_known:
            if self.link.state_age_s(now_s) > OFFBOARD_LOSS_S:     # lost again before any heartbeat
                self._fast_t = None
                self._state_gap = True
                self._set_phase(Phase.LINK_LOST, now_s)
                return
            self._resume_law(now_s)
            self._fly_law(now_s)
            if now_s - self._phase_t >= FAST_STREAM_S:
                self._command(now_s, self.link.command_offboard, FAST_RETRY_S)
            return
        if not (self.plan.offboard_reentry and hb_ok and tel.mode in ("HOLD", "POSCTL")):
            return
        if self._resume_phase in (Phase.TRANSPORT, Phase.OFFBOARD_START):
            if self._resume_phase == Phase.TRANSPORT:
                self._resume_law(now_s)
            self._fly_law(now_s)
        elif self._resume_phase == Phase.TAKEOFF and self._slot is not None:
            self._send(now_s, self._slot_setpoint(t_m, tel))
        elif self._clear is not None:
            self._send(now_s, self._clear.hold())
        if fast:
            if now_s - self._phase_t >= FAST_STREAM_S:
                self._command(now_s, self.link.command_offboard, FAST_RETRY_S)
        elif now_s - self._phase_t >= STREAM_BEFORE_OFFBOARD_S:
            self._command(now_s, self.link.command_offboard, OFFBOARD_RETRY_S)

    def _link_lost(self, now_s: float, t_m: float, tel: LinkTelemetry, hb_ok: bool) -> None:
        if hb_ok:
            self._note("heartbeat back")
            self._set_phase(self._resume_phase if tel.mode == "OFFBOARD" else Phase.FAILSAFE, now_s)

    # -- helpers -------------------------------------------------------------------------
    def _note(self, text: str) -> None:
        self.status.events.append((self._now, text))
        if len(self.status.events) > MAX_EVENTS:
            del self.status.events[:MAX_EVENTS // 2]

    def _set_phase(self, phase: Phase, now_s: float) -> None:
        if phase != self.phase:
            self._note(f"{self.phase.value} -> {phase.value}")
            self.status.phase, self._phase_t = phase, now_s
            self._cmd, self._cmd_t = None, -1e9

    def _command(self, now_s: float, send: Callable[[float], PendingCommand],
                 retry_s: float = RETRY_S) -> Optional[PendingCommand]:
        """Send a command once; again after retry_s if it was rejected or timed out."""
        c = self._cmd
        if c is None or ((c.done and not c.ok) and now_s - self._cmd_t >= retry_s) \
                or (not c.done and now_s - self._cmd_t >= 3 * retry_s + 1.0):
            self._cmd, self._cmd_t = send(now_s), now_s
        return self._cmd

    def _send(self, now_s: float, sp: Setpoint) -> None:
        self.link.send_setpoint(now_s, position_m=sp.position_m, velocity_m_s=sp.velocity_m_s,
                                acceleration_m_s2=sp.acceleration_m_s2, yaw_rad=self._yaw)
        self._delay.sent(now_s, None)      # a position setpoint: the vehicle's own loop decides the acceleration

    def _payload_estimate_m(self) -> np.ndarray:
        """The perceived payload centre, or the reference's when perception has none."""
        pay = self._perc.payload_position_m if self._perc is not None else None
        return np.asarray(pay if pay is not None else self.ref.payload_ref_m, dtype=float)

    def _reset_law(self) -> None:
        """The outer loop takes over the robot: forget its filter and integral state."""
        self.ctrl.reset()

    def _resume_law(self, now_s: float) -> None:
        """`offboard_reentry_warm`: until the autopilot has accepted OFFBOARD again, the outer loop
        starts this tick from the own present state with its slow integrals as at the hold's start
        (`OuterLoop.resume`); once accepted it runs on (and is not reset at the confirmation)."""
        if not self.plan.offboard_reentry_warm or self._obs is None or self._ref_now is None:
            return
        c = self._cmd
        if c is not None and c.ok:
            return
        first = self._resume_t != self._phase_t
        self._resume_t = self._phase_t
        self.ctrl.resume(self._obs, self._ref_now, first)

    def _warm_law(self) -> None:
        """The outer loop takes over from SlotTakeoff with the cable loaded: its state starts from
        this tick's observation and the take-off's wind feed-forward (`controller.takeoff.warm_handover`)."""
        if not self.plan.mission.controller.takeoff.warm_handover or self._obs is None or self._ref_now is None:
            self._reset_law()
            return
        lift = self.ctrl.warm_start(self._obs, self._ref_now, self._slot.wind_ff_m_s2)
        if self.plan.mission.controller.takeoff.warm_rest_length:
            # warm_rest_length: the slot starts where the robot is and stays there until
            # own_cable_slot measures the cable (then it moves at OWN_CABLE_RATE_M_S)
            self._cable_lift_m = self._cable_lift_target_m = lift

    def _fly_law(self, now_s: float) -> None:
        """This tick's observation and reference through the outer loop -> acceleration setpoint."""
        obs = self._obs
        if obs is None:                                  # no own state this tick: nothing to fly
            return
        out = self.ctrl.compute(obs, self._ref_now)
        a = np.asarray(out.acceleration_m_s2, dtype=float)
        if all_finite(a):
            self.link.send_setpoint(now_s, acceleration_m_s2=a, yaw_rad=self._yaw)
            self._delay.sent(now_s, a)
        st = self.status
        st.a_cmd_m_s2, st.virtual_node_m = a, out.virtual_node_m
        st.tension_n = float(out.terms.get("tension_n", np.nan))
        st.tension_nominal_n = float(out.terms.get("tension_nominal_n", np.nan))
        st.saturated = bool(out.terms.get("saturated", False))
        st.attached = obs.attached

    def _left_offboard(self, now_s: float) -> bool:
        """The autopilot left OFFBOARD by itself: go to FAILSAFE (True)."""
        if self._seen_offboard and self.link.telemetry.mode != "OFFBOARD":
            self._resume_phase = self.phase
            self._note(f"autopilot switched to {self.link.telemetry.mode}")
            self._set_phase(Phase.FAILSAFE, now_s)
            return True
        return False


_PHASES: dict[Phase, Callable[[Agent, float, float, LinkTelemetry, bool], None]] = {
    Phase.INIT: Agent._init, Phase.ARMING: Agent._arming, Phase.TAKEOFF: Agent._takeoff,
    Phase.OFFBOARD_START: Agent._offboard_start, Phase.TRANSPORT: Agent._transport,
    Phase.RELEASE: Agent._release, Phase.CLEAR: Agent._clearing, Phase.HOLD_CLEAR: Agent._hold_clear,
    Phase.LAND: Agent._land, Phase.FAILSAFE: Agent._failsafe, Phase.LINK_LOST: Agent._link_lost,
    Phase.DONE: Agent._done,
}
