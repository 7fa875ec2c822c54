"""AutopilotBank: the PX4-style autopilot of every vehicle in the world, wired together.

One `update(t_s, truth)` per autopilot tick (250 Hz by default) runs, for all vehicles at once,
the modules in PX4's order at two rates: every tick the attitude/gyro estimate, attitude
control, rate control and mixer; every `nav_every`-th tick (EKF2_PREDICT_US: 83.3 Hz) the
position estimate, hover thrust estimator, commander (failsafes, land detector, auto-disarm),
flight tasks and position control, whose outputs are held in between. Each module owns its
state and runs its own step; the bank only passes one module's published outputs to the next
and publishes the results. Returns the (N, 4) normalised motor commands. Commands (arm,
takeoff, ...) are per vehicle and return MAV_RESULT values (`CommandResult`); see
docs/AUTOPILOT.md.
"""
from __future__ import annotations

import math

import numpy as np

from sim.airframe import Airframe
from sim.autopilot.api import (CommandResult, FlightMode, LandedState, OffboardAttitude, OffboardSetpoint, SwarmEstimates,
                               VehicleEstimate)
from sim.autopilot.attitude_control import AttitudeControl
from sim.autopilot.commander import Commander
from sim.autopilot.estimator import EstimatorNoise, StateEstimator
from sim.autopilot.flight_tasks import FlightTasks
from sim.autopilot.hover_thrust_estimator import G_M_S2, HoverThrustEstimator
from sim.autopilot.inner_loop import InnerLoop, inner_step, tick_step
from sim.autopilot import offboard_attitude
from sim.autopilot.guided import GuidedTasks
from sim.autopilot.manual import ManualControl
from sim.autopilot.mixer import Mixer
from sim.autopilot.nav_loop import (COM_STATE, EST_STATE, HOVER_PARAMS, HTE_STATE, MISSION_SP, NEEDS_ATTITUDE,
                                    NEEDS_GUIDED, NEEDS_MANUAL, OFFBOARD_SP, POS_CTL_LAST, POS_CTL_STATE, SETPOINTS,
                                    TAKEOFF_PARAMS, TASK_STATE, ControlOut, PreOut, Setpoints, empty_control_out,
                                    empty_pre_out, empty_setpoints, nav_control, nav_post, nav_pre)
from sim.autopilot.navigator import Navigator, VehicleNav
from sim.autopilot.params import ParamStore, ParamTable
from sim.autopilot.position_control import PositionControl, hover_thrust_in_use
from sim.autopilot.rate_control import RateControl
from sim.state import WorldState

_OFFBOARD = int(FlightMode.OFFBOARD)      # plain int: IntEnum members are slow against arrays

# Airframe-specific defaults, as a PX4 airframe file sets them with `param set-default`: the
# 650 mm quad's yaw inertia (0.11 kg m^2) against its small k_m/k_f makes PX4's generic
# MC_YAWRATE_P 0.2 / I 0.1 oscillate on a 90 deg yaw step (+-30 deg for 7 s, measured on the
# test integrator); 0.5 / 0.2 settles within 2 deg in 2 s.
# PD_GRIPPER_TO 0.2 s: the cable hook's servo travel (PX4's default 3 s is for a generic gripper)
AIRFRAME_DEFAULTS = {"quadrotor": {"MC_YAWRATE_P": 0.5, "MC_YAWRATE_I": 0.2, "PD_GRIPPER_TO": 0.2}}


class AutopilotBank:
    """N PX4-style autopilots as arrays (one row per vehicle)."""

    def __init__(self, n: int, airframe: Airframe, dt_s: float, rng: np.random.Generator,
                 thrust_scale: np.ndarray, mass_kg: np.ndarray, gnss_noise_m: float, home_alt_m: float,
                 *, imu_noise: bool = True, ekf2_predict_us: float | None = None):
        self.n, self.airframe, self.dt_s = int(n), airframe, float(dt_s)
        self.home_alt_m = float(home_alt_m)
        self.thrust_scale = np.broadcast_to(np.asarray(thrust_scale, dtype=float), (self.n,)).copy()
        self.mass_kg = np.broadcast_to(np.asarray(mass_kg, dtype=float), (self.n,)).copy()
        self.table = ParamTable(self.n)
        self.table["MAV_SYS_ID"][:] = np.arange(1, self.n + 1)
        for name, value in AIRFRAME_DEFAULTS.get(airframe.name, {}).items():
            self.table[name][:] = value
        self.params = [ParamStore(self.table, i) for i in range(self.n)]
        # Hover thrust prior: weight over full thrust (what a tuned MPC_THR_HOVER would say).
        hover0 = np.minimum(np.maximum(self.mass_kg * G_M_S2 / (airframe.max_thrust_n * self.thrust_scale), 0.1), 0.8)
        self.table["MPC_THR_HOVER"][:] = hover0
        # Multi-rate (PX4): everything that runs on EKF2's vehicle_local_position (position
        # estimate, HTE, commander/land detector, flight tasks, position control) every
        # `nav_every` ticks; attitude estimate, attitude/rate control and mixer every tick.
        if ekf2_predict_us is not None:
            if not self.table.set(0, "EKF2_PREDICT_US", ekf2_predict_us):
                raise ValueError(f"EKF2_PREDICT_US {ekf2_predict_us!r}: not an integer in [1000, 20000] us")
            self.table["EKF2_PREDICT_US"][:] = self.table["EKF2_PREDICT_US"][0]
        self.nav_every = nav_divider(float(self.table["EKF2_PREDICT_US"][0]), self.dt_s)
        self.nav_dt_s = self.nav_every * self.dt_s
        self._tick = 0
        self.est = StateEstimator(self.n, self.dt_s, rng, EstimatorNoise.from_gnss(gnss_noise_m, imu_noise),
                                  nav_dt_s=self.nav_dt_s)
        self.hte = HoverThrustEstimator(self.n, self.nav_dt_s, self.table, hover0, airframe.motor_time_constant_s)
        self.commander = Commander(self.n, self.table, self.est)
        self.navigator = Navigator(self.n, self.table, self.commander)
        self.commander.auto_modes = self.navigator.engage
        self.tasks = FlightTasks(self.n, self.nav_dt_s, self.table)
        self.guided = GuidedTasks(self.n, self.nav_dt_s, self.table, self.commander)
        self.manual = ManualControl(self.n, self.nav_dt_s, self.table, self.commander)
        self._att_on = np.zeros(self.n, dtype=bool)      # offboard attitude / rate target in use
        self._att_on_any = False
        self._plain_cache: dict[str, tuple] = {}
        self.pos_ctl = PositionControl(self.n, self.nav_dt_s, self.table,
                                       hover_thrust_in_use(self.table, self.hte.hover_thrust))
        self.att_ctl = AttitudeControl(self.n, self.table)
        self.rate_ctl = RateControl(self.n, self.dt_s, self.table)
        self.mixer = Mixer(self.n, airframe, self.thrust_scale)
        self.inner = InnerLoop(self.att_ctl, self.rate_ctl, self.mixer, self.commander)
        # the table's live columns (updated in place), as nav_loop's groups
        self._hover_params, self._takeoff_params = HOVER_PARAMS(self.table), TAKEOFF_PARAMS(self.table)
        self.t_s = 0.0
        # Published controller outputs (telemetry: ATTITUDE_TARGET, POSITION_TARGET_LOCAL_NED, ...)
        self.att_sp_wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (self.n, 1))
        self.thrust_sp = np.zeros(self.n)          # collective, normalised
        self.rate_sp_rad_s = np.zeros((self.n, 3))
        self.motor_cmd = np.zeros((self.n, 4))

    # --- state arrays (contract) --------------------------------------------------------------
    @property
    def mode(self) -> np.ndarray:
        return self.commander.mode

    @property
    def armed(self) -> np.ndarray:
        return self.commander.armed

    @property
    def landed_state(self) -> np.ndarray:
        return self.commander.landed_state

    @property
    def failsafe(self) -> np.ndarray:
        return self.commander.failsafe

    @property
    def estimate_valid(self) -> bool:
        """The estimator has run at least once (before that its arrays hold no estimate: PX4
        publishes no attitude or position until its EKF has initialised)."""
        return self._tick > 0

    @property
    def hover_thrust(self) -> np.ndarray:
        """Hover thrust in use: the HTE estimate (MPC_USE_HTE=1) or MPC_THR_HOVER."""
        return hover_thrust_in_use(self.table, self.hte.hover_thrust)

    @property
    def pos_sp_m(self) -> np.ndarray:
        return self.tasks.pos_sp

    @property
    def vel_sp_m_s(self) -> np.ndarray:
        return self.pos_ctl.vel_sp

    @property
    def acc_sp_m_s2(self) -> np.ndarray:
        return self.pos_ctl.acc_sp

    # --- commands (per vehicle; the MAVLink endpoint calls these) -----------------------------
    def arm(self, i: int, force: bool = False) -> CommandResult:
        return self.commander.arm(i, force)

    def disarm(self, i: int, force: bool = False) -> CommandResult:
        return self.commander.disarm(i, force)

    def takeoff(self, i: int, altitude_m: float | None = None) -> CommandResult:
        """altitude_m above home (ENU z); None or NaN -> MIS_TAKEOFF_ALT."""
        return self.commander.takeoff(i, altitude_m)

    def land(self, i: int) -> CommandResult:
        return self.commander.land(i)

    def hold(self, i: int) -> CommandResult:
        return self.commander.hold(i)

    def set_mode(self, i: int, mode: FlightMode) -> CommandResult:
        if mode in (FlightMode.POSCTL, FlightMode.ALTCTL):      # need manual control (sim.autopilot.manual)
            return self.manual.set_mode(i, mode)
        return self.commander.set_mode(i, mode)

    def set_manual_control(self, i: int, x: float, y: float, z: float, r: float, t_s: float) -> CommandResult:
        """MANUAL_CONTROL sticks (MAVLink units); DENIED when out of range or not accepted."""
        return self.manual.record(i, x, y, z, r, t_s)

    def set_offboard_setpoint(self, i: int, sp: OffboardSetpoint, t_s: float) -> CommandResult:
        """Record the setpoint (used in OFFBOARD) and its arrival time (offboard availability
        and loss checks). DENIED (ignored) when nothing is set or a value is infinite."""
        return self.commander.stream.record(i, sp, t_s)

    def set_offboard_attitude(self, i: int, sp: OffboardAttitude, t_s: float) -> CommandResult:
        """SET_ATTITUDE_TARGET (sim.autopilot.offboard_attitude): recorded like an offboard
        setpoint; DENIED (ignored) for a bad quaternion, thrust or rate."""
        return self.commander.stream.record_attitude(i, sp, t_s)

    def reposition(self, i: int, target_m, yaw_rad: float = math.nan, speed_m_s: float = math.nan) -> CommandResult:
        """MAV_CMD_DO_REPOSITION: Hold mode flying to `target_m` (ENU, NaN component: keep)."""
        return self.guided.reposition(i, target_m, yaw_rad, speed_m_s)

    def orbit(self, i: int, radius_m: float, velocity_m_s: float, yaw_behaviour: float, center_m,
              alt_m: float) -> CommandResult:
        """MAV_CMD_DO_ORBIT (PX4's orbit flight task; sim.autopilot.guided)."""
        return self.guided.orbit(i, radius_m, velocity_m_s, yaw_behaviour, center_m, alt_m)

    def change_speed(self, i: int, speed_type: float, speed_m_s: float) -> CommandResult:
        """MAV_CMD_DO_CHANGE_SPEED: the cruise speed of Hold-mode repositions."""
        return self.guided.change_speed(i, speed_type, speed_m_s)

    def nav(self, i: int) -> VehicleNav:
        """Vehicle i's mission, fence and rally points (the MAVLink mission protocol's store)."""
        return self.navigator.vehicle(i)

    def armable(self, i: int) -> bool:
        """Prearm checks pass (SYS_STATUS PREARM_CHECK health bit): arm() would be accepted."""
        return self.commander.armable(i)

    def offboard_available(self, i: int) -> bool:
        return self.commander.offboard_available(i)

    def pop_status_text(self, i: int) -> list[tuple[int, str]]:
        """STATUSTEXT messages (MAV_SEVERITY, text) queued since the last call."""
        return self.commander.pop_status_text(i)

    def estimate(self, i: int) -> VehicleEstimate:
        e, c = self.est, self.commander
        return VehicleEstimate(
            t_s=self.t_s, position_m=e.pos_m[i].copy(), velocity_m_s=e.vel_m_s[i].copy(),
            acceleration_m_s2=e.acc_m_s2[i].copy(), quaternion_wxyz=e.quat_wxyz[i].copy(),
            body_rates_rad_s=e.rates_rad_s[i].copy(), armed=bool(c.armed[i]), mode=FlightMode(int(c.mode[i])),
            landed_state=LandedState(int(c.landed_state[i])), thrust_setpoint=float(self.thrust_sp[i]),
            hover_thrust=float(self.hover_thrust[i]), failsafe=bool(c.failsafe[i]),
            extras={"hover_thrust_valid": bool(self.hte.valid[i]), "offboard_available": self.offboard_available(i),
                    "armable": self.armable(i),
                    "home_alt_m": self.home_alt_m, "attitude_sp_wxyz": self.att_sp_wxyz[i].copy(),
                    "position_sp_m": self.tasks.pos_sp[i].copy(), "velocity_sp_m_s": self.pos_ctl.vel_sp[i].copy(),
                    "acceleration_sp_m_s2": self.pos_ctl.acc_sp[i].copy(),
                    "body_rates_sp_rad_s": self.rate_sp_rad_s[i].copy()})

    def estimates(self) -> "SwarmEstimates":
        """Every vehicle's estimate at once, as (N, ...) array copies (row i = `estimate(i)`'s
        vectors): one call per tick instead of N `estimate` objects (used by the sensor suite)."""
        e = self.est
        return SwarmEstimates(self.t_s, e.pos_m.copy(), e.vel_m_s.copy(), e.acc_m_s2.copy(),
                              e.quat_wxyz.copy(), e.rates_rad_s.copy())

    # --- the tick -------------------------------------------------------------------------------
    def update(self, t_s: float, truth: WorldState) -> np.ndarray:
        """One autopilot tick for all vehicles; returns motor commands (N, 4) in [0, 1].
        The navigation part runs on every `nav_every`-th tick (the first one included)."""
        self.t_s = float(t_s)
        nav_tick = self._tick % self.nav_every == 0
        self._tick += 1
        if not nav_tick:                           # attitude estimate, loss check and inner loop in one call
            est, com = self.est, self.commander
            att = est.att_args(truth)
            loss = com.loss_check_args(self.t_s)
            inner = self._inner_args()
            if tick_step(*att, *loss, *inner):
                return self._publish_inner(inner)
            com.offboard_lost_events()
            return self._update_inner()
        self.est.update_att(truth)
        self.commander.check_offboard_loss(self.t_s)
        self.est.update_nav(truth)
        self._update_nav()
        return self._update_inner()

    def _inner_args(self) -> tuple:
        est = self.est
        return self.inner.args(est.quat_wxyz, est.body_z, est.rates_rad_s, self.pos_ctl.att_sp, self.tasks.yaw_rate_ff,
                               self.pos_ctl.collective, self.commander.stream.att,
                               self._att_on if self._att_on_any else None)

    def _publish_inner(self, args: tuple) -> np.ndarray:
        self.rate_sp_rad_s, self.motor_cmd = self.inner.publish(args)
        return self.motor_cmd

    def _update_inner(self) -> np.ndarray:
        """Every tick: attitude control -> rate control -> mixer."""
        args = self._inner_args()
        inner_step(*args)
        return self._publish_inner(args)

    def _update_nav(self) -> None:
        """EKF2 rate (every `nav_every` ticks, dt = nav_dt_s): HTE, commander, flight tasks,
        position control (thrust and attitude setpoint); the array work in `nav_loop`'s two
        compiled calls (each module's state read off it as a named group right before the call,
        the outputs allocated here (`empty_*`) and stored back by name), the per-vehicle events
        and the navigator in Python between them."""
        est, com, pc, hte, tasks, p = self.est, self.commander, self.pos_ctl, self.hte, self.tasks, self.table
        n = self.n
        # The HTE fuses last tick's thrust (what the vehicle is responding to) once the
        # smooth-takeoff ramp is over and not while touching the ground.
        pre_t = empty_pre_out(n)
        events, auto = nav_pre(self.t_s, COM_STATE(com), EST_STATE(est), HTE_STATE(hte), self._plain("hte", hte._params),
                               POS_CTL_STATE(pc), POS_CTL_LAST(pc), self._hover_params,
                               self._plain("land", com.land_params()), pre_t)
        pre = PreOut._make(pre_t)
        hte.hover_thrust, pc.hover_thrust, com.ground_contact = pre.hte_hover_thrust, pre.hover_thrust, pre.ground_contact
        if events:
            com.tick_events(pre.landed_now, pre.done, pre.expire)
        nav = self.navigator
        nav.update(self.t_s, self.nav_dt_s, est.pos_m, est.vel_m_s, auto > 0)
        att = com.stream.att
        gains, tilt = pc.current_gains()
        gains = self._plain("pos_ctl", gains)
        mode_changed, sp_t, ctl_t = np.empty(n, dtype=bool), empty_setpoints(n), empty_control_out(n)
        flags = nav_post(self.t_s, COM_STATE(com), EST_STATE(est), hte.var, self._takeoff_params, TASK_STATE(tasks),
                         self._plain("tasks", tasks._params), OFFBOARD_SP(com.stream), MISSION_SP(nav),
                         self.guided.goto_on, att.kind, POS_CTL_STATE(pc), gains, tilt, mode_changed, sp_t, ctl_t)
        sp, ctl = Setpoints._make(sp_t), ControlOut._make(ctl_t)
        tasks.pos_sp, tasks.vel_sp, tasks.acc_sp, tasks.yaw_sp = sp.pos_sp, sp.vel_sp, sp.acc_sp, sp.yaw_sp
        tasks.yaw_rate_ff, tasks.want_takeoff = sp.yaw_rate_ff, sp.want_takeoff
        att_on = None
        if flags:
            if flags & NEEDS_GUIDED:
                self.guided.update(tasks, mode_changed, est.pos_m, est.yaw_rad)
            if flags & NEEDS_MANUAL:
                self.manual.update(tasks, est.pos_m, est.yaw_rad)
            if flags & NEEDS_ATTITUDE:
                att_on = offboard_attitude.active(att, com.mode, _OFFBOARD)
                if att_on.any():
                    tasks.want_takeoff |= offboard_attitude.want_takeoff(att, att_on & com.armed, p["MPC_THR_MIN"],
                                                                         pc.hover_thrust)
            # the setpoints as the guided / manual tasks left them (they may have replaced the arrays)
            nav_control(self.t_s, COM_STATE(com), EST_STATE(est), hte.var, self._takeoff_params, SETPOINTS(tasks),
                        POS_CTL_STATE(pc), gains, tilt, ctl_t)
        pc.vel_sp, pc.acc_sp, pc.thr_sp, pc.collective, pc.att_sp = (ctl.vel_sp, ctl.acc_sp, ctl.thr_sp, ctl.collective,
                                                                     ctl.att_sp)
        if (att_on is not None and att_on.any()) or self._att_on_any:
            att_on = (np.zeros(n, bool) if att_on is None else att_on) & ~ctl.idle
            pc.reset(att_on)
            offboard_attitude.override_attitude(att, att_on, pc.att_sp, pc.collective, tasks.yaw_rate_ff)
            self._att_on = att_on
            self._att_on_any = bool(att_on.any())
        self.att_sp_wxyz = pc.att_sp
        self.thrust_sp = pc.collective.copy()

    def _plain(self, key: str, params: tuple) -> tuple:
        """A module's parameter NamedTuple as a plain tuple (what `nav_loop` takes), rebuilt when the
        module has rebuilt its NamedTuple."""
        hit = self._plain_cache.get(key)
        if hit is None or hit[0] is not params:
            hit = self._plain_cache[key] = (params, tuple(params))
        return hit[1]


def nav_divider(ekf2_predict_us: float, dt_s: float) -> int:
    """Autopilot ticks per EKF2 update: the whole number of IMU samples closest to
    EKF2_PREDICT_US (ties up, as C roundf in PX4's IMU down-sampler); at least 1."""
    return max(1, int(math.floor(ekf2_predict_us / (dt_s * 1e6) + 0.5 + 1e-9)))
