"""The agent's manoeuvres outside the outer loop, each with its own state; the phase machine
(flightstack/agent.py) decides when they run and sends what they return.

- `FlyClear`: after letting go, position setpoints on a straight ramp away from the payload
  and up, to a point clear of platform edges (flightstack/landing.py); `hold()` keeps the robot
  at its end point.
- `HookUp`: where a joining robot waits to be hooked on: on its bearing from the payload, low
  enough that its cable reaches with 10 % to spare.
- `FallReaction`: its own vehicle sinking faster than a healthy formation ever does, for a
  while, while hooked on (motors or autopilot failed): time to open the gripper; with a thrust
  share, not while the vehicle is upright and its own thrust (IMU and load cell) still carries
  that share of its weight (a healthy robot pulled down by its cable).
- `SlotTakeoff` (`controller.takeoff.hold_position`): an OFFBOARD take-off over the armed point
  with the stack's own wind integral, then (pretension_fraction) a slow rise until the own load
  cell feels the cable, a hold, and a lift on the shared reference before the outer loop.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from flightstack.control.types import all_finite
from flightstack.landing import LandingSurfaces, landing_margin_m
from flightstack.plan import RobotPlan
from mission.schema import HANDOVER_MAX_RISE_M, TakeoffControl

CLEAR_SPEED_M_S = 1.5
CLEAR_MARGIN_M = 3.0           # beyond the perception range when leaving mid-flight
FINAL_CLEAR_OUT_M = 3.0        # out from the payload after the planned (final) release
CLEAR_CLIMB_M = 2.0
CLEAR_ARRIVED_M = 0.5          # the ramp is done and the robot is this close to its end point
LAND_DRIFT_M = 0.5             # an autopilot's LAND drifts downwind this far (Beaufort 4, docs/PX4.md "Landing clear of edges")
JOIN_REACH = 0.9               # a joining robot comes within this share of its cable length
JOIN_MAX_RADIUS = 0.7          # ... at most this share of its cable length out from the payload
FALL_DETECT_S = 0.2            # sustained descent faster than fall_release_speed_m_s -> release
FALL_KEEP_TILT_DEG = 45.0      # fall_release_thrust_share: upright = tilted less than PX4's MPC_TILTMAX_AIR default
FALL_THRUST_TAU_S = 0.1        # ... low-pass of the own thrust estimate (IMU ~10 Hz, load cell ~17 Hz)
TAKEOFF_LEAD_M = 0.3           # the climb setpoint runs at most this far above the robot (> PX4's 0.2 m trigger)
TAKEOFF_ARRIVED_M = 0.15       # climb done: within this of the take-off altitude
AIRBORNE_M = 0.15              # the wind integral runs once this far above the armed altitude
XY_FF_MAX_M_S2 = 3.0           # cap of the wind feed-forward (Beaufort 4 on 2.6 kg needs ~2); not a PX4 parameter:
                               # PX4 limits an offboard acceleration setpoint only by MPC_TILTMAX_AIR / MPC_THR_MAX
TENSION_TAU_S = 0.04           # load-cell low-pass for the pretension test (a stiff cable: stop at once)
CREEP_M_S = 0.05               # a held robot whose cable went slack again creeps up at this rate ...
SLACK_SHARE = 0.3              # ... below this share of the pretension
HANDOVER_TAU_S = 0.4           # load-cell low-pass for the hand-over test (the law's own, kernels.TENSION_TAU_S)
PAYLOAD_Z_TAU_S = 0.3          # paced lift: low-pass of the perceived payload altitude (camera range noise ~5 %)
LIFT_VZ_TAU_S = 0.1            # paced lift: low-pass of the own climb rate (velocity noise ~ the GNSS noise)
LIFTOFF_VZ_M_S = 0.12          # ... a robot held by a resting payload on a taut cable climbing this fast: it left the ground


@dataclass(frozen=True)
class Setpoint:
    """A position setpoint (ENU) with optional velocity and acceleration feed-forwards (NaN
    components: not set)."""
    position_m: np.ndarray
    velocity_m_s: Optional[np.ndarray] = None
    acceleration_m_s2: Optional[np.ndarray] = None


def _outward(here_m: np.ndarray, centre_m: np.ndarray, bearing_rad: float) -> np.ndarray:
    """Horizontal unit vector from the centre to here (the design bearing when on top of it)."""
    out = here_m[:2] - centre_m[:2]
    norm = float(np.linalg.norm(out))
    return out / norm if norm > 1e-3 else np.array([math.cos(bearing_rad), math.sin(bearing_rad)])


def clear_landing_surfaces(plan: RobotPlan) -> LandingSurfaces:
    """The surfaces a robot that flew clear may land on (its mission's platforms), with the margin
    of its half-width, its GNSS error, CLEAR_ARRIVED_M (LAND may begin that far from the end point)
    and LAND_DRIFT_M (the descent's own drift)."""
    return LandingSurfaces.from_mission(plan.mission, landing_margin_m(plan.mission, CLEAR_ARRIVED_M + LAND_DRIFT_M))


class FlyClear:
    """A straight ramp at CLEAR_SPEED_M_S from `start_m` (where the robot let go) to `target_m`."""

    def __init__(self, start_m, target_m, t0_s: float, speed_m_s: float = CLEAR_SPEED_M_S):
        self.start_m = np.array(start_m, dtype=float)
        self.target_m = np.array(target_m, dtype=float)
        self.t0_s = float(t0_s)
        self._span = self.target_m - self.start_m
        self._dur_s = max(float(np.linalg.norm(self._span)) / speed_m_s, 1e-3)

    @classmethod
    def away_from(cls, plan: RobotPlan, here_m, centre_m, *, mid_flight: bool, t0_s: float) -> "FlyClear":
        """Out from the payload centre (its estimate or reference) and CLEAR_CLIMB_M up: beyond the
        others' perception range when leaving mid-flight, FINAL_CLEAR_OUT_M after the final release;
        the end point is where the robot will land, so it is moved to the nearest point clear of
        the mission's platform edges (`clear_landing_surfaces`), and the ramp ends CLEAR_CLIMB_M
        above the highest platform top under its path (a robot below a top it is sent onto
        would otherwise fly into the wall)."""
        here = np.array(here_m, dtype=float)
        out = _outward(here, np.asarray(centre_m, dtype=float), plan.bearing_rad)
        dist = (plan.perception_range_m + CLEAR_MARGIN_M) if mid_flight else FINAL_CLEAR_OUT_M
        surfaces = clear_landing_surfaces(plan)
        xy = surfaces.landing_point(here[:2] + dist * out)
        floor_m = surfaces.highest_top_m(here[:2], xy, plan.mission.controller.vehicle_half_width_m)
        return cls(here, np.array([*xy, max(here[2], floor_m) + CLEAR_CLIMB_M]), t0_s)

    def _progress(self, now_s: float) -> float:
        return min(1.0, (now_s - self.t0_s) / self._dur_s)

    def setpoint(self, now_s: float) -> Setpoint:
        """The ramp point at now_s, with the ramp's velocity while it runs."""
        s = self._progress(now_s)
        vel = self._span / self._dur_s if s < 1.0 else np.zeros(3)
        return Setpoint(self.start_m + s * self._span, vel)

    def arrived(self, now_s: float, here_m) -> bool:
        """The ramp has ended and the robot is within CLEAR_ARRIVED_M of its end point."""
        here = np.asarray(here_m, dtype=float)
        return self._progress(now_s) >= 1.0 and float(np.linalg.norm(here - self.target_m)) < CLEAR_ARRIVED_M

    def hold(self) -> Setpoint:
        """Stay at the end point."""
        return Setpoint(self.target_m)


class HookUp:
    """Where a joining robot waits for its hook's switch: on its bearing from the payload at
    r = min(design radius, JOIN_MAX_RADIUS L), high enough above the payload hook that the cable
    spans JOIN_REACH L."""

    def __init__(self, plan: RobotPlan):
        d, length = plan.design, plan.cable_length_m
        self.bearing_rad = plan.bearing_rad
        self.radius_m = min(plan.design_radius_m, JOIN_MAX_RADIUS * length)
        self._half_height_m, self._hook_below_m = d.half_height_m, d.hook_below_m
        self._rise_m = math.sqrt(max((JOIN_REACH * length) ** 2 - self.radius_m ** 2, 0.0))   # hook to hook

    def setpoint(self, here_m, payload_m) -> Setpoint:
        """The hook-up point for the payload (estimate or reference) at `payload_m`."""
        pay = np.asarray(payload_m, dtype=float)
        out = _outward(np.asarray(here_m, dtype=float), pay, self.bearing_rad)
        z = pay[2] + self._half_height_m + self._rise_m + self._hook_below_m
        return Setpoint(np.array([*(pay[:2] + self.radius_m * out), z]))


class FallReaction:
    """Hooked on and sinking faster than `speed_m_s` (the robot's own velocity estimate) for
    FALL_DETECT_S: a healthy formation never descends that fast, so the vehicle is failing and
    should let go rather than drag the others down. speed_m_s None: never. With `tilt_deg`, also
    when the own attitude is tilted more than that for FALL_DETECT_S (the autopilot limits a
    healthy vehicle's tilt to MPC_TILTMAX_AIR; one motor out rolls it over in ~0.3 s, before its
    descent reaches the speed; tilt_deg None: not).

    With `thrust_share` the descent does not release a vehicle that is upright (tilt below
    FALL_KEEP_TILT_DEG) while its own vertical thrust, estimated from Newton on its own body,
    T_z = m (a_z + g) - F_z (a: the IMU's kinematic acceleration, F: the own load cell's force on
    the robot, m: its nominal mass), low-passed over FALL_THRUST_TAU_S, is at least thrust_share
    x m g: its motors carry it, so it sinks because its cable pulls it down (neighbours that let
    go, a sinking payload), and letting go would drop the payload on the others. A free-falling
    vehicle (all motors out) reads T_z ~ 0, one hanging on its cable below the payload reads
    T_z < 0 (the cable pulls it up), one motor out rolls it over: released as before. The
    descent's clock keeps running while the vehicle is kept, so it lets go at once when the thrust
    or the attitude goes. thrust_share None: off (no thrust estimate used)."""

    def __init__(self, speed_m_s: Optional[float], detect_s: float = FALL_DETECT_S, tilt_deg: Optional[float] = None,
                 thrust_share: Optional[float] = None, mass_kg: float = 1.0, gravity_m_s2: float = 9.81):
        self.speed_m_s = speed_m_s
        self.detect_s = detect_s
        self.tilt_deg = tilt_deg
        self.thrust_share = thrust_share
        self.mass_kg = float(mass_kg)
        self.gravity_m_s2 = float(gravity_m_s2)
        self._since_s: Optional[float] = None
        self._tilt_since_s: Optional[float] = None
        self._thrust_n = math.nan          # low-passed own vertical thrust estimate (N)
        self._thrust_t_s: Optional[float] = None
        self.kept = False                  # the last sample's descent was not released: upright, thrust on

    @property
    def thrust_n(self) -> float:
        """The low-passed own vertical thrust estimate (N; NaN until a finite sample came)."""
        return self._thrust_n

    def thrust_estimate(self, now_s: float, accel_z_m_s2: float, cable_force_z_n: float) -> float:
        """Feed one sample of the own IMU's vertical kinematic acceleration and the own load
        cell's vertical force on the robot; returns the low-passed vertical thrust estimate
        m (a_z + g) - F_z (NaN until a finite sample came; a non-finite sample is skipped)."""
        a, f = float(accel_z_m_s2), float(cable_force_z_n)
        if math.isfinite(a) and math.isfinite(f):
            t = self.mass_kg * (a + self.gravity_m_s2) - f
            if self._thrust_t_s is None or not math.isfinite(self._thrust_n):
                self._thrust_n = t
            else:
                self._thrust_n += (t - self._thrust_n) * min(1.0, max(now_s - self._thrust_t_s, 0.0) / FALL_THRUST_TAU_S)
            self._thrust_t_s = now_s
        return self._thrust_n

    def triggered(self, now_s: float, vertical_velocity_m_s: float, hooked: bool, tilt_deg: float = math.nan) -> bool:
        """Feed one sample; True once the descent (or the tilt) has lasted detect_s (with a thrust
        share: and the vehicle is not upright with its thrust on, `thrust_estimate`)."""
        self.kept = False
        if self.tilt_deg is not None and self._tilted(now_s, tilt_deg, hooked):
            return True
        vz = float(vertical_velocity_m_s)
        if self.speed_m_s is None or not hooked or not math.isfinite(vz):
            self._since_s = None
            return False
        if vz < -self.speed_m_s:
            if self._since_s is None:
                self._since_s = now_s
            if now_s - self._since_s < self.detect_s:
                return False
            if self.thrust_share is not None and self._carried(tilt_deg):
                self.kept = True
                return False
            return True
        self._since_s = None
        return False

    def _carried(self, tilt_deg: float) -> bool:
        """Upright and the own thrust estimate carries thrust_share of the weight."""
        return (math.isfinite(tilt_deg) and tilt_deg < FALL_KEEP_TILT_DEG and math.isfinite(self._thrust_n)
                and self._thrust_n >= self.thrust_share * self.mass_kg * self.gravity_m_s2)

    def _tilted(self, now_s: float, tilt_deg: float, hooked: bool) -> bool:
        if not hooked or not math.isfinite(tilt_deg) or tilt_deg <= self.tilt_deg:
            self._tilt_since_s = None
            return False
        if self._tilt_since_s is None:
            self._tilt_since_s = now_s
        return now_s - self._tilt_since_s >= self.detect_s


def tilt_deg(q_wxyz) -> float:
    """Angle between the body's up axis and the world's (degrees) from a unit (w, x, y, z)
    quaternion (FLU body in ENU, or FRD in NED: the same angle)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    bz = 1.0 - 2.0 * (x * x + y * y)
    return math.degrees(math.acos(min(1.0, max(-1.0, bz))))


class SlotTakeoff:
    """OFFBOARD take-off that keeps the robot over `armed_m` (x, y where it was armed) and takes
    the cable up without a snatch. Stages: "climb" at climb_speed_m_s to `climb_alt_m` (the
    setpoint leads the robot by at most TAKEOFF_LEAD_M); with a pretension force, "pretension":
    rising at pretension_speed_m_s (at most to `search_top_m`) until the low-passed own
    load-cell tension reaches `pretension_n` (felt during the climb too: the climb stops);
    "hold" until mission time `lift_t_s`; "lift": the altitude follows the payload reference's
    rise since the hold altitude was found (the rest altitude; for a robot that found its cable
    during the lift, the reference of that moment; a robot still searching keeps rising on top);
    "done" once that rise reaches handover_rise_m (without pretension: once the climb is done).
    With paced_lift_lead_m the lift first waits for the payload to leave the ground: the setpoint
    runs at most that far above the robot (the autopilot's pull grows at its integrator's pace
    and no position error builds up under a resting payload) until the perceived payload has
    risen liftoff_detect_m (unseen: the robot climbs on its taut cable; or liftoff_wait_max_s passed); then it
    holds there and the robot's own copy of the reference starts the lift (`reference_delay_s`:
    the shared clock minus this delay, for the rest of the flight), with its velocity fed forward.
    Only while engaged (OFFBOARD) does anything step. Horizontally the position
    setpoint stays at the armed point and an acceleration feed-forward (xy_p_1_s2 e + xy_i_1_s3
    integral of e, e the own horizontal error, while airborne) leaves no offset in a steady
    wind (PX4's velocity integrator is slow and reset before the take-off ramp)."""

    STAGES = ("climb", "pretension", "hold", "lift", "done")

    def __init__(self, cfg: TakeoffControl, armed_m, climb_alt_m: float, search_top_m: float, pretension_n: Optional[float],
                 lift_t_s: float, dt_s: float, planned_n: Optional[float] = None):
        self.cfg = cfg
        self.armed_m = np.array(armed_m, dtype=float)
        self.climb_alt_m = float(climb_alt_m)
        self.search_top_m = max(float(search_top_m), self.climb_alt_m)
        self.pretension_n = pretension_n
        self.planned_n = planned_n                    # the robot's planned (hanging) tension: the hand-over test
        self._tension_slow = 0.0
        self.lift_t_s = float(lift_t_s)
        self.dt_s = float(dt_s)
        self.stage = "climb"
        self.z_sp_m = float(self.armed_m[2])
        self.felt = False
        self._int_xy = np.zeros(2)
        self._tension_f = 0.0
        self._rest_ref_z: Optional[float] = None     # payload reference altitude before lift_t_s (at rest)
        self._hold_ref_z: Optional[float] = None     # ... when the hold altitude was found (the cable felt)
        self._lift_ref0: Optional[float] = None      # ... the one the lift's rise is measured from
        self.paced = cfg.paced_lift_lead_m is not None and pretension_n is not None
        self.lifted = False                          # paced: the payload was seen leaving the ground
        self._delay_s = 0.0                          # paced: the reference's delay, fixed at the lift-off
        self._pay_rest_z: Optional[float] = None     # paced: perceived payload altitude at rest (low-passed)
        self._pay_z_f: Optional[float] = None        # paced: perceived payload altitude, low-passed
        self._vz_f = 0.0                             # paced: own climb rate, low-passed

    @property
    def done(self) -> bool:
        return self.stage == "done"

    def _feel(self, tension_n: float) -> bool:
        t = float(tension_n) if math.isfinite(tension_n) else 0.0
        self._tension_f += (t - self._tension_f) * min(1.0, self.dt_s / TENSION_TAU_S)
        self._tension_slow += (t - self._tension_slow) * min(1.0, self.dt_s / HANDOVER_TAU_S)
        self.felt = self.felt or (self.pretension_n is not None and self._tension_f >= self.pretension_n)
        return self.felt

    @property
    def wind_ff_m_s2(self) -> np.ndarray:
        """The horizontal wind feed-forward the integral holds now (m/s^2, capped): what the outer
        loop's horizontal integral starts from at the hand-over."""
        ff = self.cfg.xy_i_1_s3 * self._int_xy
        norm = float(np.linalg.norm(ff))
        return ff * (XY_FF_MAX_M_S2 / norm) if norm > XY_FF_MAX_M_S2 else ff

    def _note_reference(self, t_m: float, payload_ref_z_m: float) -> None:
        """Keep the payload reference altitude while t_m < lift_t_s (the payload at rest): the
        lift's rise is measured from it, also for a robot that reaches the lift stage late."""
        if math.isfinite(t_m) and math.isfinite(payload_ref_z_m) and (t_m < self.lift_t_s or self._rest_ref_z is None):
            self._rest_ref_z = float(payload_ref_z_m)

    def reference_delay_s(self, t_m: float) -> float:
        """How far this robot's reference runs behind the shared clock (paced lift): while waiting
        for the lift-off the reference stays at its transport_start_s state; from the lift-off on
        the delay is fixed. 0 without paced_lift_lead_m or before transport_start_s."""
        if self.paced and not self.lifted and math.isfinite(t_m) and t_m > self.lift_t_s:
            return t_m - self.lift_t_s
        return self._delay_s

    def _watch_liftoff(self, t_m: float, here_z_m: float, vz_m_s: float, payload_z_m: float) -> None:
        """Paced lift: the perceived payload altitude low-passed (its value at transport_start_s is
        the rest), then the lift-off test from transport_start_s on: the perceived payload risen
        liftoff_detect_m, or (payload unseen) the robot itself climbing at LIFTOFF_VZ_M_S on a taut
        cable while the setpoint pulls, or the wait is over. The own climb is not used while the
        payload is seen: a robot on a taut cable also rises a few cm while the resting payload tilts
        or slides under it (seed 3: 8 cm at up to 0.2 m/s, 1 s before the payload left)."""
        seen = math.isfinite(payload_z_m)
        if seen:
            a = min(1.0, self.dt_s / PAYLOAD_Z_TAU_S)
            self._pay_z_f = payload_z_m if self._pay_z_f is None else self._pay_z_f + a * (payload_z_m - self._pay_z_f)
        if math.isfinite(vz_m_s):
            self._vz_f += (vz_m_s - self._vz_f) * min(1.0, self.dt_s / LIFT_VZ_TAU_S)
        if t_m < self.lift_t_s:
            self._pay_rest_z = self._pay_z_f
            return
        c = self.cfg
        up = self._pay_rest_z is not None and self._pay_z_f - self._pay_rest_z >= c.liftoff_detect_m
        taut = self.stage == "lift" and self.felt and self._tension_f >= SLACK_SHARE * self.pretension_n
        if up or (taut and not seen and self._vz_f >= LIFTOFF_VZ_M_S) or t_m - self.lift_t_s >= c.liftoff_wait_max_s:
            self._delay_s = max(t_m - self.lift_t_s, 0.0)
            self.lifted = True
            if self.stage == "lift" and self.felt:
                self.z_sp_m = min(self.z_sp_m, here_z_m)           # hold: the re-timed reference lifts from here

    def setpoint(self, t_m: float, here_m, tension_n: float, payload_ref_z_m: float, engaged: bool,
                 cable_ff_m_s2=None, payload_z_m: float = math.nan, payload_ref_vz_m_s: float = 0.0,
                 vz_m_s: float = math.nan) -> Setpoint:
        """This tick's setpoint. engaged: the autopilot is in OFFBOARD; before that (and whenever
        it is not) nothing steps but the load-cell filter: the setpoint stays where it is (at first
        the armed altitude, so the stream does not ask for a take-off), without feed-forward.
        cable_ff_m_s2: horizontal acceleration that cancels the own load cell's pull (added).
        payload_z_m (perceived, NaN: unseen), payload_ref_vz_m_s, vz_m_s (own): the paced lift's inputs."""
        here = np.asarray(here_m, dtype=float)
        c, dt = self.cfg, self.dt_s
        vz = 0.0
        felt = self._feel(tension_n)
        self._note_reference(t_m, payload_ref_z_m)
        if not engaged:
            return Setpoint(np.array([self.armed_m[0], self.armed_m[1], self.z_sp_m + self._rise(payload_ref_z_m)]),
                            np.zeros(3), np.array([0.0, 0.0, np.nan]))
        if self.stage == "climb":
            if felt:
                self._hold_at(here, payload_ref_z_m)
            else:
                vz = c.climb_speed_m_s
                self.z_sp_m = min(self.z_sp_m + vz * dt, self.climb_alt_m, float(here[2]) + TAKEOFF_LEAD_M)
                if abs(float(here[2]) - self.climb_alt_m) < TAKEOFF_ARRIVED_M:
                    self.stage, vz = ("done" if self.pretension_n is None else "pretension"), 0.0
                    self.z_sp_m = self.climb_alt_m
        elif self.stage == "pretension" and felt:
            self._hold_at(here, payload_ref_z_m)
        if self.stage in ("pretension", "hold") and math.isfinite(t_m) and t_m >= self.lift_t_s \
                and math.isfinite(payload_ref_z_m):
            held = self.stage == "hold" and self._hold_ref_z is not None
            self.stage, self._lift_ref0 = "lift", (self._hold_ref_z if held else self._rest_ref_z)
        if self.paced and not self.lifted and math.isfinite(t_m):
            self._watch_liftoff(t_m, float(here[2]), float(vz_m_s), float(payload_z_m))
        rise = self._rise(payload_ref_z_m)
        pulling = self.paced and not self.lifted and self.stage == "lift" and felt
        if self.stage in ("pretension", "lift") and not felt:   # still looking for the cable
            vz = c.pretension_speed_m_s
            self.z_sp_m = min(self.z_sp_m + vz * dt, self.search_top_m)
        elif pulling:                                            # the payload rests: the setpoint leads by at most the lead
            self.z_sp_m = max(self.z_sp_m, min(float(here[2]) + c.paced_lift_lead_m, self.search_top_m))
        elif self.stage in ("hold", "lift") and self._tension_f < SLACK_SHARE * self.pretension_n:
            vz = CREEP_M_S                                       # taut once, slack again: creep back up
            self.z_sp_m = min(self.z_sp_m + vz * dt, self.search_top_m)
        if self.paced and self.lifted and self.stage == "lift" and vz == 0.0 and math.isfinite(payload_ref_vz_m_s):
            vz = float(payload_ref_vz_m_s)                       # the re-timed lift, its velocity fed forward
        if self.stage == "lift" and rise >= c.handover_rise_m and self._cable_loaded(rise) \
                and (not self.paced or self.lifted):
            self.stage = "done"
        if float(here[2]) > self.armed_m[2] + AIRBORNE_M:
            self._int_xy += (self.armed_m[:2] - here[:2]) * dt
        ff_i = c.xy_i_1_s3 * self._int_xy
        norm = float(np.linalg.norm(ff_i))
        if norm > XY_FF_MAX_M_S2:
            ff_i *= XY_FF_MAX_M_S2 / norm
            self._int_xy *= XY_FF_MAX_M_S2 / norm                # anti-windup at the cap
        ff = ff_i + c.xy_p_1_s2 * (self.armed_m[:2] - here[:2])
        if cable_ff_m_s2 is not None and all_finite(cable_ff_m_s2):
            ff = ff + np.asarray(cable_ff_m_s2, dtype=float)[:2]
        norm = float(np.linalg.norm(ff))
        if norm > XY_FF_MAX_M_S2:
            ff *= XY_FF_MAX_M_S2 / norm
        return Setpoint(np.array([self.armed_m[0], self.armed_m[1], self.z_sp_m + rise]),
                        np.array([0.0, 0.0, vz]), np.array([ff[0], ff[1], np.nan]))

    def _hold_at(self, here_m: np.ndarray, payload_ref_z_m: float) -> None:
        """The cable is felt: hold here; the hold altitude belongs to the reference of this moment
        (the rest altitude, or where the lift had got to for a robot that found its cable late)."""
        self.stage, self.z_sp_m = "hold", min(self.z_sp_m, float(here_m[2]))
        self._hold_ref_z = float(payload_ref_z_m) if math.isfinite(payload_ref_z_m) else self._rest_ref_z

    def _cable_loaded(self, rise_m: float) -> bool:
        """handover_tension_fraction: the own cable (0.4 s low-pass) carries that share of the
        planned tension, i.e. the payload hangs on it (or the rise passed HANDOVER_MAX_RISE_M)."""
        frac = self.cfg.handover_tension_fraction
        if frac is None or self.planned_n is None:
            return True
        return self._tension_slow >= frac * self.planned_n or rise_m >= HANDOVER_MAX_RISE_M

    def _rise(self, payload_ref_z_m: float) -> float:
        """How far the payload reference has risen since the rest altitude (0 before the lift)."""
        if self.stage not in ("lift", "done") or self._lift_ref0 is None or not math.isfinite(payload_ref_z_m):
            return 0.0
        return max(float(payload_ref_z_m) - self._lift_ref0, 0.0)
