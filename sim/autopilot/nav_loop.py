"""The autopilot's navigation-rate chain in two compiled calls, for all vehicles.

Each stage is its own module's kernel, compiled into these calls (as `inner_loop` does for the
every-tick chain): `nav_pre` = the hover thrust estimator (`hover_thrust_estimator`, on the
`flying_mask` / `ramp_mask` masks), the hover thrust in use (`hover_in_use`) and its bumpless
change (`hover_thrust_shift`), the land detector (`land_detector`); then, in Python, the land
detector's events and the navigator; `nav_post` = the flight tasks (`flight_tasks`, consuming
the commander's mode-change flags) and, unless guided / manual / offboard-attitude work needs
Python between them, the takeoff trigger (`takeoff_trigger`, `reset_var`), the climb limit
(`climb_limit`) and position control with its attitude setpoint (`control_step`); else
`nav_control` does that part after the Python. Before: ~13 dispatches, ~15 numpy calls on (N,)
masks and as many wrappers per navigation tick. The modules keep their state and their
Python methods; this module holds only the wiring. The parameter NamedTuples (`HteParams`,
`LandDetectorParams`, `FlightTaskParams`, `PosCtlGains`) come in as plain tuples and are rebuilt
inside: numba types a NamedTuple of arrays at ~1.5-4 us per call, a plain tuple at ~0.3-1 us.
"""
from __future__ import annotations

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


@njit(cache=True)
def nav_pre(t, armed, landed, mode, latched, takeoff_t, has_flown, ground_t, since, ground_contact_prev, ramp_t,
            pos, vel, acc, rates, thr_sp, lag_a, hte_dt, hp_t, h_old, h_out, lagged, var, acc_var, resid_mean,
            innovation, test_ratio, ratio_lpf, use_hte, thr_hover, hover_new, pc_hover, pc_acc_sp, vel_int,
            collective, vel_sp, tko_target, cp_t, ground_contact, landed_now, done, expire):
    """HTE (fusing where flying, past the takeoff ramp and off the ground) -> hover thrust in use
    and the integrator's bumpless shift -> land detector (vel_sp NaN: 0). Returns how many
    vehicles have a land-detector event (landed_now | done | expire) and how many are in MISSION
    or RTL (the events do not change that: takeoff completion leaves TAKEOFF, disarming keeps the
    mode)."""
    n = armed.shape[0]
    hp, cp = HteParams(*hp_t), LandDetectorParams(*cp_t)
    fuse, ramp = np.empty(n, np.bool_), np.empty(n, np.bool_)
    flying_mask(armed, landed, fuse)
    ramp_mask(latched, t, takeoff_t, ramp_t, ramp)
    for i in range(n):
        fuse[i] = fuse[i] and not ramp[i] and not ground_contact_prev[i]
    hover_thrust_estimator(fuse, acc[:, 2], thr_sp[:, 2], vel, lag_a, hte_dt, hp, h_old, h_out, lagged, var, acc_var,
                           resid_mean, innovation, test_ratio, ratio_lpf)
    hover_in_use(use_hte, thr_hover, h_out, hover_new)
    hover_thrust_shift(hover_new, pc_hover, pc_acc_sp, vel_int)
    vsz = np.empty(n)
    for i in range(n):
        v = vel_sp[i, 2]
        vsz[i] = 0.0 if v != v else v
    land_detector(t, armed, landed, mode, latched, takeoff_t, has_flown, ground_t, since, collective, hover_new, vsz,
                  vel, rates, pos[:, 2], tko_target[:, 2], cp, ground_contact, landed_now, done, expire)
    events, auto = 0, 0
    for i in range(n):
        if landed_now[i] or done[i] or expire[i]:
            events += 1
        if mode[i] == _MISSION or mode[i] == _RTL:
            auto += 1
    return events, auto


@njit(cache=True)
def nav_control(t, want, armed, landed, mode, latched, takeoff_t, has_flown, since, started, err_init, var,
                ramp_t, vz_max_up, tko_speed, z_vel_p_acc, pos, vel, acc, pos_sp, vel_ff, acc_ff, yaw_sp, body_z, hover,
                tilt, gains_t, dt, vel_int, vel_dot, idle, vel_sp_out, acc_sp_out, thr_out, coll_out, att_out):
    """Takeoff trigger (HTE variance reset where started) -> climb limit -> position control and
    attitude setpoint (idle written to `idle`). Returns how many started."""
    n = armed.shape[0]
    gains = PosCtlGains(*gains_t)
    takeoff_trigger(want, t, armed, landed, latched, takeoff_t, has_flown, since, started)
    count = 0
    for i in range(n):
        if started[i]:
            count += 1
    if count:
        reset_var(started, err_init, var)
    in_ramp, tko_mode, vz_up = np.empty(n, np.bool_), np.empty(n, np.bool_), np.empty(n)
    ramp_mask(latched, t, takeoff_t, ramp_t, in_ramp)
    for i in range(n):
        tko_mode[i] = mode[i] == _TAKEOFF
    climb_limit(t, in_ramp, takeoff_t, tko_mode, vz_max_up, tko_speed, z_vel_p_acc, ramp_t, vz_up)
    idle_mask(armed, landed, latched, idle)
    control_step(pos, vel, acc, pos_sp, vel_ff, acc_ff, hover, tilt, vz_up, gains, dt, in_ramp, idle, vel_int,
                 vel_dot, body_z, yaw_sp, vel_sp_out, acc_sp_out, thr_out, coll_out, att_out)
    return count


@njit(cache=True)
def nav_post(dt, mode, armed, landed, latched, mode_changed, changed_out, takeoff_t, ramp_t, pos, yaw, hold_pos,
             tko_target, land_xy, s_pos, s_vel, s_acc, s_yaw, s_yaw_rate, nav_pos, nav_vel, nav_acc, nav_land, tp_t,
             tko_ramp_z, yaw_sp, pos_sp, vel_sp, acc_sp, yaw_rate_ff, want, goto_on, att_kind,
             t, has_flown, since, started, err_init, var, vz_max_up, tko_speed, z_vel_p_acc, vel, acc, body_z, hover,
             tilt, gains_t, vel_int, vel_dot, idle, vel_sp_out, acc_sp_out, thr_out, coll_out, att_out):
    """The commander's mode-change flags into changed_out (then cleared) -> flight tasks -> the
    NEEDS_* flags of the Python work that must come next (guided flight, manual control,
    offboard attitude targets); none: `nav_control` at once."""
    n = mode.shape[0]
    tp = FlightTaskParams(*tp_t)
    in_ramp = np.empty(n, np.bool_)
    for i in range(n):
        changed_out[i] = mode_changed[i]
        mode_changed[i] = False
    ramp_mask(latched, t, takeoff_t, ramp_t, in_ramp)
    flight_tasks(dt, mode, armed, landed, latched, changed_out, in_ramp, pos, yaw, hold_pos, tko_target, land_xy,
                 s_pos, s_vel, s_acc, s_yaw, s_yaw_rate, nav_pos, nav_vel, nav_acc, nav_land, tp, tko_ramp_z, yaw_sp,
                 pos_sp, vel_sp, acc_sp, yaw_rate_ff, want)
    flags = 0
    for i in range(n):
        m = mode[i]
        if goto_on[i] or m == _ORBIT:
            flags |= NEEDS_GUIDED
        if m == _POSCTL or m == _ALTCTL:
            flags |= NEEDS_MANUAL
        if att_kind[i] != 0:
            flags |= NEEDS_ATTITUDE
    if flags == 0:
        nav_control(t, want, armed, landed, mode, latched, takeoff_t, has_flown, since, started, err_init, var, ramp_t,
                    vz_max_up, tko_speed, z_vel_p_acc, pos, vel, acc, pos_sp, vel_sp, acc_sp, yaw_sp, body_z, hover, tilt,
                    gains_t, dt, vel_int, vel_dot, idle, vel_sp_out, acc_sp_out, thr_out, coll_out, att_out)
    return flags
