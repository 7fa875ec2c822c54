"""The autopilot's navigation-rate chain in two compiled calls, for all vehicles.

Each stage is its own module's kernel, compiled into these calls (as `inner_loop` does for the
every-tick chain): `nav_pre` = the hover thrust estimator (`hover_thrust_estimator`, on the
`flying_mask` / `ramp_mask` masks), the hover thrust in use (`hover_in_use`) and its bumpless
change (`hover_thrust_shift`), the land detector (`land_detector`); then, in Python, the land
detector's events and the navigator; `nav_post` = the flight tasks (`flight_tasks`, consuming
the commander's mode-change flags) and, unless guided / manual / offboard-attitude work needs
Python between them, the takeoff trigger (`takeoff_trigger`, `reset_var`), the climb limit
(`climb_limit`) and position control with its attitude setpoint (`control_step`); else
`nav_control` does that part after the Python. The modules keep their state and their Python
methods; this module holds only the wiring.

The state goes in as a few named groups, NamedTuples of one owner's arrays: `ComState`
(commander), `EstState` (estimator), `HteState`, `PosCtlState` / `PosCtlLast` (position
control), `TaskState` (flight tasks), `OffboardSp` (the offboard stream), `MissionSp`
(navigator), `HoverParams` / `TakeoffParams` (parameter table, PX4 names). Each
group is read off its owner by field name (`read_group`: the module's attributes, or the
table's columns) into a plain tuple and rebuilt by name inside the kernels: numba types a
NamedTuple argument at ~1.5-4 us per call, a plain tuple like its arrays passed one by one
(~0.05-0.08 us per array: a group holds what its kernel uses, as far as it can). The
parameter NamedTuples (`HteParams`, `LandDetectorParams`, `FlightTaskParams`, `PosCtlGains`)
come in as plain tuples the same way. The outputs (`PreOut`, `Setpoints`, `ControlOut`) are
fresh arrays each tick, allocated by the bank (`empty_pre_out`, `empty_setpoints`, `empty_control_out`),
filled in place and read back by field name (`_make`): numba returning arrays costs ~0.4 us
each, allocating them in Python ~0.15.
"""
from __future__ import annotations

from operator import attrgetter, itemgetter
from typing import Callable, NamedTuple

import numpy as np

from protocol.jit_cache import refresh_if_stale
from sim.autopilot import api, commander as _com_mod, flight_tasks as _ft_mod, hover_thrust_estimator as _hte_mod, jit
from sim.autopilot import position_control as _pc_mod
from sim.autopilot.api import FlightMode
from sim.autopilot.commander import LandDetectorParams, flying_mask, idle_mask, land_detector, ramp_mask, takeoff_trigger
from sim.autopilot.flight_tasks import FlightTaskParams, flight_tasks
from sim.autopilot.hover_thrust_estimator import HteParams, hover_thrust_estimator, reset_var
from sim.autopilot.jit import njit
from sim.autopilot.position_control import PosCtlGains, climb_limit, control_step, hover_in_use, hover_thrust_shift

refresh_if_stale(__file__, jit.__file__, api.__file__, _com_mod.__file__, _ft_mod.__file__, _hte_mod.__file__,
                 _pc_mod.__file__)

_TAKEOFF, _POSCTL, _ALTCTL, _ORBIT, _MISSION, _RTL = (int(FlightMode[k]) for k in (
    "TAKEOFF", "POSCTL", "ALTCTL", "ORBIT", "MISSION", "RTL"))
NEEDS_GUIDED, NEEDS_MANUAL, NEEDS_ATTITUDE = 1, 2, 4     # nav_post's flags: Python work before nav_control


# --- the input groups: arrays their owner updates in place (or republishes between ticks) ----
class ComState(NamedTuple):
    """The commander's arrays (`Commander` attributes of these names; `land_cond_since` is
    `_land_cond_since`). `ground_contact` is the last tick's (nav_pre returns the new one)."""
    armed: np.ndarray
    landed_state: np.ndarray
    mode: np.ndarray
    takeoff_latched: np.ndarray
    takeoff_t: np.ndarray
    has_flown: np.ndarray
    ground_t: np.ndarray
    land_cond_since: np.ndarray
    ground_contact: np.ndarray
    takeoff_target: np.ndarray
    hold_pos: np.ndarray
    land_xy: np.ndarray
    mode_changed: np.ndarray


class EstState(NamedTuple):
    """The estimate (`StateEstimator` attributes)."""
    pos_m: np.ndarray
    vel_m_s: np.ndarray
    acc_m_s2: np.ndarray
    rates_rad_s: np.ndarray
    yaw_rad: np.ndarray
    body_z: np.ndarray


class HteState(NamedTuple):
    """The hover thrust estimator's filter (`HoverThrustEstimator` attributes; `lag_a` is `_lag_a`)."""
    hover_thrust: np.ndarray
    thrust_lagged: np.ndarray
    var: np.ndarray
    acc_var: np.ndarray
    resid_mean: np.ndarray
    innovation: np.ndarray
    test_ratio: np.ndarray
    ratio_lpf: np.ndarray
    lag_a: float
    dt_s: float


class PosCtlState(NamedTuple):
    """The position controller's state (`PositionControl` attributes): the hover thrust in use,
    the velocity integrator and derivative filter."""
    hover_thrust: np.ndarray
    vel_int: np.ndarray
    vel_dot: np.ndarray
    dt_s: float


class PosCtlLast(NamedTuple):
    """The position controller's last outputs (`PositionControl` attributes), which the HTE and
    the land detector read."""
    thr_sp: np.ndarray
    acc_sp: np.ndarray
    vel_sp: np.ndarray
    collective: np.ndarray


class TaskState(NamedTuple):
    """The flight tasks' state (`FlightTasks` attributes): held yaw, takeoff ramp altitude."""
    yaw_sp: np.ndarray
    tko_ramp_z: np.ndarray
    dt_s: float


class OffboardSp(NamedTuple):
    """The latest offboard setpoint (`OffboardStream` attributes)."""
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray


class MissionSp(NamedTuple):
    """The navigator's published setpoint (`Navigator` attributes)."""
    pos_sp: np.ndarray
    vel_sp: np.ndarray
    acc_sp: np.ndarray
    land: np.ndarray


class HoverParams(NamedTuple):
    """(N,) parameter columns, by PX4 name, of nav_pre's wiring: the takeoff ramp (the HTE does
    not fuse on it) and the hover thrust in use."""
    MPC_TKO_RAMP_T: np.ndarray
    MPC_USE_HTE: np.ndarray
    MPC_THR_HOVER: np.ndarray


class TakeoffParams(NamedTuple):
    """(N,) parameter columns, by PX4 name, of nav_post's wiring: the takeoff ramp, the HTE
    variance reset at takeoff, the climb limit."""
    MPC_TKO_RAMP_T: np.ndarray
    HTE_HT_ERR_INIT: np.ndarray
    MPC_Z_VEL_MAX_UP: np.ndarray
    MPC_TKO_SPEED: np.ndarray
    MPC_Z_VEL_P_ACC: np.ndarray


class Setpoints(NamedTuple):
    """The flight tasks' outputs, position control's inputs (`FlightTasks` attributes)."""
    pos_sp: np.ndarray
    vel_sp: np.ndarray
    acc_sp: np.ndarray
    yaw_sp: np.ndarray
    yaw_rate_ff: np.ndarray
    want_takeoff: np.ndarray


# --- the outputs: fresh arrays each navigation tick, allocated by the bank (`empty_*`) -------
class PreOut(NamedTuple):
    """nav_pre's: the HTE's new estimate, the hover thrust in use, the land detector's stage 1
    (ground contact) and its event masks."""
    hte_hover_thrust: np.ndarray
    hover_thrust: np.ndarray
    ground_contact: np.ndarray
    landed_now: np.ndarray
    done: np.ndarray
    expire: np.ndarray


class ControlOut(NamedTuple):
    """Position control's outputs (`PositionControl` attributes) and the idle mask."""
    vel_sp: np.ndarray
    acc_sp: np.ndarray
    thr_sp: np.ndarray
    collective: np.ndarray
    att_sp: np.ndarray
    idle: np.ndarray


def empty_pre_out(n: int) -> tuple:
    """`PreOut`'s arrays for n robots, in its field order (filled in place by nav_pre)."""
    return (np.empty(n), np.empty(n), np.empty(n, np.bool_), np.empty(n, np.bool_), np.empty(n, np.bool_),
            np.empty(n, np.bool_))


def empty_setpoints(n: int) -> tuple:
    """`Setpoints`' arrays for n robots, in its field order."""
    return np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n), np.empty(n), np.empty(n, np.bool_)


def empty_control_out(n: int) -> tuple:
    """`ControlOut`'s arrays for n robots, in its field order."""
    return np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n), np.empty((n, 4)), np.empty(n, np.bool_)


def read_group(group: type, owner_attrs: dict[str, str] | None = None, *, items: bool = False) -> Callable:
    """A reader of `group`'s fields off their owner, as a plain tuple in field order: the owner's
    attributes of the fields' names (`owner_attrs`: field -> attribute where they differ), or with
    `items` its items (the parameter table's columns)."""
    owner_attrs = owner_attrs or {}
    if not set(owner_attrs) <= set(group._fields):
        raise ValueError(f"{group.__name__} has no fields {sorted(set(owner_attrs) - set(group._fields))}")
    names = [owner_attrs.get(f, f) for f in group._fields]
    return itemgetter(*names) if items else attrgetter(*names)


COM_STATE = read_group(ComState, {"land_cond_since": "_land_cond_since"})
EST_STATE = read_group(EstState)
HTE_STATE = read_group(HteState, {"lag_a": "_lag_a"})
POS_CTL_STATE = read_group(PosCtlState)
POS_CTL_LAST = read_group(PosCtlLast)
TASK_STATE = read_group(TaskState)
OFFBOARD_SP = read_group(OffboardSp)
MISSION_SP = read_group(MissionSp)
HOVER_PARAMS = read_group(HoverParams, items=True)
TAKEOFF_PARAMS = read_group(TakeoffParams, items=True)
SETPOINTS = read_group(Setpoints)


@njit(cache=True)
def nav_pre(t, com_t, est_t, hte_t, hte_params_t, pc_t, last_t, par_t, land_params_t, out_t):
    """HTE (fusing where flying, past the takeoff ramp and off the ground) -> hover thrust in use
    and the integrator's bumpless shift -> land detector (vel_sp NaN: 0), into `out_t` (PreOut).
    Returns how many vehicles have a land-detector event (landed_now | done | expire) and how
    many are in MISSION or RTL (the events do not change that: takeoff completion leaves
    TAKEOFF, disarming keeps the mode)."""
    c, e, h, pc, last = ComState(*com_t), EstState(*est_t), HteState(*hte_t), PosCtlState(*pc_t), PosCtlLast(*last_t)
    par, o = HoverParams(*par_t), PreOut(*out_t)
    hp, cp = HteParams(*hte_params_t), LandDetectorParams(*land_params_t)
    n = c.armed.shape[0]
    fuse, ramp = np.empty(n, np.bool_), np.empty(n, np.bool_)
    flying_mask(c.armed, c.landed_state, fuse)
    ramp_mask(c.takeoff_latched, t, c.takeoff_t, par.MPC_TKO_RAMP_T, ramp)
    for i in range(n):
        fuse[i] = fuse[i] and not ramp[i] and not c.ground_contact[i]
    h_new, hover = o.hte_hover_thrust, o.hover_thrust
    hover_thrust_estimator(fuse, e.acc_m_s2[:, 2], last.thr_sp[:, 2], e.vel_m_s, h.lag_a, h.dt_s, hp, h.hover_thrust,
                           h_new, h.thrust_lagged, h.var, h.acc_var, h.resid_mean, h.innovation, h.test_ratio,
                           h.ratio_lpf)
    hover_in_use(par.MPC_USE_HTE, par.MPC_THR_HOVER, h_new, hover)
    hover_thrust_shift(hover, pc.hover_thrust, last.acc_sp, pc.vel_int)
    vsz = np.empty(n)
    for i in range(n):
        v = last.vel_sp[i, 2]
        vsz[i] = 0.0 if v != v else v
    land_detector(t, c.armed, c.landed_state, c.mode, c.takeoff_latched, c.takeoff_t, c.has_flown, c.ground_t,
                  c.land_cond_since, last.collective, hover, vsz, e.vel_m_s, e.rates_rad_s, e.pos_m[:, 2],
                  c.takeoff_target[:, 2], cp, o.ground_contact, o.landed_now, o.done, o.expire)
    events, auto = 0, 0
    for i in range(n):
        if o.landed_now[i] or o.done[i] or o.expire[i]:
            events += 1
        if c.mode[i] == _MISSION or c.mode[i] == _RTL:
            auto += 1
    return events, auto


@njit(cache=True)
def _control(t, c, e, hte_var, par, sp, pc, gains, tilt, out):
    """Takeoff trigger (HTE variance reset where started) -> climb limit -> position control and
    attitude setpoint into `out` (a ControlOut; idle written to out.idle), on the hover thrust in
    use `pc.hover_thrust`."""
    n = c.armed.shape[0]
    started = np.empty(n, np.bool_)
    takeoff_trigger(sp.want_takeoff, t, c.armed, c.landed_state, c.takeoff_latched, c.takeoff_t, c.has_flown,
                    c.land_cond_since, started)
    count = 0
    for i in range(n):
        if started[i]:
            count += 1
    if count:
        reset_var(started, par.HTE_HT_ERR_INIT, hte_var)
    in_ramp, tko_mode, vz_up = np.empty(n, np.bool_), np.empty(n, np.bool_), np.empty(n)
    ramp_mask(c.takeoff_latched, t, c.takeoff_t, par.MPC_TKO_RAMP_T, in_ramp)
    for i in range(n):
        tko_mode[i] = c.mode[i] == _TAKEOFF
    climb_limit(t, in_ramp, c.takeoff_t, tko_mode, par.MPC_Z_VEL_MAX_UP, par.MPC_TKO_SPEED, par.MPC_Z_VEL_P_ACC,
                par.MPC_TKO_RAMP_T, vz_up)
    idle_mask(c.armed, c.landed_state, c.takeoff_latched, out.idle)
    control_step(e.pos_m, e.vel_m_s, e.acc_m_s2, sp.pos_sp, sp.vel_sp, sp.acc_sp, pc.hover_thrust, tilt, vz_up, gains, pc.dt_s,
                 in_ramp, out.idle, pc.vel_int, pc.vel_dot, e.body_z, sp.yaw_sp, out.vel_sp, out.acc_sp, out.thr_sp,
                 out.collective, out.att_sp)


@njit(cache=True)
def nav_control(t, com_t, est_t, hte_var, par_t, sp_t, pc_t, gains_t, tilt, out_t):
    """`_control` (takeoff trigger -> climb limit -> position control) after the Python work:
    the groups as plain tuples, `out_t` the ControlOut nav_post left unfilled."""
    _control(t, ComState(*com_t), EstState(*est_t), hte_var, TakeoffParams(*par_t), Setpoints(*sp_t),
             PosCtlState(*pc_t), PosCtlGains(*gains_t), tilt, ControlOut(*out_t))


@njit(cache=True)
def nav_post(t, com_t, est_t, hte_var, par_t, task_t, task_params_t, off_t, mis_t, goto_on, att_kind, pc_t, gains_t,
             tilt, mode_changed_out, sp_t, ctl_t):
    """The commander's mode-change flags into mode_changed_out (then cleared) -> flight tasks into
    `sp_t` (Setpoints) -> the NEEDS_* flags of the Python work that must come next (guided
    flight, manual control, offboard attitude targets, by `goto_on` and `att_kind`), returned;
    none: `_control` at once into `ctl_t` (ControlOut), else nav_control does it after the Python."""
    c, e, ts, off, mis = ComState(*com_t), EstState(*est_t), TaskState(*task_t), OffboardSp(*off_t), MissionSp(*mis_t)
    tp = FlightTaskParams(*task_params_t)
    par, sp = TakeoffParams(*par_t), Setpoints(*sp_t)
    n = c.mode.shape[0]
    in_ramp = np.empty(n, np.bool_)
    for i in range(n):
        mode_changed_out[i] = c.mode_changed[i]
        c.mode_changed[i] = False
        sp.yaw_sp[i] = ts.yaw_sp[i]                       # the held yaw, updated by the flight tasks
    ramp_mask(c.takeoff_latched, t, c.takeoff_t, par.MPC_TKO_RAMP_T, in_ramp)
    flight_tasks(ts.dt_s, c.mode, c.armed, c.landed_state, c.takeoff_latched, mode_changed_out, in_ramp, e.pos_m,
                 e.yaw_rad, c.hold_pos, c.takeoff_target, c.land_xy, off.pos, off.vel, off.acc, off.yaw, off.yaw_rate,
                 mis.pos_sp, mis.vel_sp, mis.acc_sp, mis.land, tp, ts.tko_ramp_z, sp.yaw_sp, sp.pos_sp, sp.vel_sp,
                 sp.acc_sp, sp.yaw_rate_ff, sp.want_takeoff)
    flags = 0
    for i in range(n):
        m = c.mode[i]
        if goto_on[i] or m == _ORBIT:
            flags |= NEEDS_GUIDED
        if m == _POSCTL or m == _ALTCTL:
            flags |= NEEDS_MANUAL
        if att_kind[i] != 0:
            flags |= NEEDS_ATTITUDE
    if flags == 0:
        _control(t, c, e, hte_var, par, sp, PosCtlState(*pc_t), PosCtlGains(*gains_t), tilt,
                 ControlOut(*ctl_t))
    return flags
