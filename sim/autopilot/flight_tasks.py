"""Setpoint generation per flight mode (PX4's flight tasks) for N vehicles.

Produces position / velocity / acceleration setpoints (ENU, NaN = not set), the yaw setpoint
and yaw-rate feed-forward for the position controller, and `want_takeoff` (PX4's takeoff
trigger: a position setpoint 0.2 m above, a climb-rate setpoint above 0.3 m/s or an upward
acceleration setpoint above 0.3 m/s^2; never in LAND or MANUAL):
- LOITER / POSCTL / MANUAL: hold `hold_pos` (MANUAL has no sticks here: sticks centred);
- TAKEOFF: climb at MPC_TKO_SPEED along a ramped altitude setpoint to the takeoff target,
  slowing at TAKEOFF_DECEL_M_S2 near it;
- LAND: hold the horizontal land point, descend at MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1,
  MPC_LAND_SPEED below MPC_LAND_ALT2, interpolated between;
- OFFBOARD: the latest streamed setpoint, as is;
- MISSION / RTL: the navigator's setpoint, velocity and acceleration feed-forward, or (its `land` flag) the
  LAND descent at its x, y.
Yaw is held at its last value when not commanded (latched at the current heading while idle
and at a mode change). One compiled step (`flight_tasks`) at the navigation rate.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from protocol.jit_cache import refresh_if_stale
from sim.autopilot import api
from sim.autopilot.api import FlightMode, LandedState
from sim.autopilot.commander import Commander
from sim.autopilot.jit import njit
from sim.autopilot.navigator import Navigator
from sim.autopilot.params import ParamTable

refresh_if_stale(__file__, api.__file__)        # the mode / landed-state values compiled in

TAKEOFF_TRIGGER_ALT_M = 0.2
TAKEOFF_TRIGGER_VEL_M_S = 0.3
TAKEOFF_TRIGGER_ACC_M_S2 = 0.3
TAKEOFF_DECEL_M_S2 = 1.0      # the takeoff climb rate tapers off like a braking trajectory

_MANUAL, _POSCTL, _TAKEOFF, _LOITER, _LAND, _OFFBOARD, _MISSION, _RTL = (int(FlightMode[k]) for k in (
    "MANUAL", "POSCTL", "TAKEOFF", "LOITER", "LAND", "OFFBOARD", "MISSION", "RTL"))
_ON_GROUND = int(LandedState.ON_GROUND)


class FlightTaskParams(NamedTuple):
    """(N,) live parameter arrays, by their PX4 names in lower case."""
    mpc_tko_speed: np.ndarray
    mpc_land_alt1: np.ndarray
    mpc_land_alt2: np.ndarray
    mpc_land_speed: np.ndarray
    mpc_z_vel_max_dn: np.ndarray

    @classmethod
    def from_table(cls, p: ParamTable) -> "FlightTaskParams":
        return cls(*(p[f.upper()] for f in cls._fields))


class FlightTasks:
    """State: the takeoff altitude ramp `tko_ramp_z`, the held yaw `yaw_sp`. Outputs of the last
    update: `pos_sp`, `vel_sp`, `acc_sp` (N, 3) (NaN = not set), `yaw_sp`, `yaw_rate_ff` (N,),
    `want_takeoff` (N,) bool."""

    def __init__(self, n: int, dt_s: float, params: ParamTable):
        self.n, self.dt_s, self.p = n, dt_s, params
        self._params = FlightTaskParams.from_table(params)
        self.pos_sp = np.full((n, 3), np.nan)
        self.vel_sp = np.full((n, 3), np.nan)
        self.acc_sp = np.full((n, 3), np.nan)
        self.yaw_sp = np.zeros(n)
        self.yaw_rate_ff = np.zeros(n)
        self.tko_ramp_z = np.zeros(n)
        self.want_takeoff = np.zeros(n, dtype=bool)

    def update(self, com: Commander, mode_changed: np.ndarray, pos: np.ndarray, yaw: np.ndarray,
               in_ramp: np.ndarray, nav: Navigator) -> None:
        """com: the commander's mode, arming, landed state, targets and offboard stream;
        mode_changed (N,) bool (`Commander.take_mode_changed`); pos (N, 3), yaw (N,) estimate;
        in_ramp (N,): smooth-takeoff ramp running (the altitude ramp then waits at the vehicle);
        nav: the navigator's setpoints for MISSION / RTL."""
        n, s = self.n, com.stream
        pos_sp, vel_sp, acc_sp = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        yaw_sp, self.yaw_rate_ff, self.want_takeoff = self.yaw_sp.copy(), np.empty(n), np.empty(n, dtype=bool)
        flight_tasks(self.dt_s, com.mode, com.armed, com.landed_state, com.takeoff_latched, mode_changed, in_ramp, pos,
                     yaw, com.hold_pos, com.takeoff_target, com.land_xy, s.pos, s.vel, s.acc, s.yaw, s.yaw_rate,
                     nav.pos_sp, nav.vel_sp, nav.acc_sp, nav.land, self._params, self.tko_ramp_z, yaw_sp, pos_sp, vel_sp, acc_sp, self.yaw_rate_ff, self.want_takeoff)
        self.pos_sp, self.vel_sp, self.acc_sp, self.yaw_sp = pos_sp, vel_sp, acc_sp, yaw_sp


@njit(cache=True)
def flight_tasks(dt, mode, armed, landed, latched, mode_changed, in_ramp, pos, yaw, hold_pos, tko_target, land_xy,
                 s_pos, s_vel, s_acc, s_yaw, s_yaw_rate, nav_pos, nav_vel, nav_acc, nav_land, tp, tko_ramp_z, yaw_sp, pos_sp, vel_sp, acc_sp, yaw_rate_ff,
                 want):
    """Setpoints per mode (NaN = not set), yaw and the takeoff trigger for every vehicle
    (tp: `FlightTaskParams`; tko_ramp_z and yaw_sp updated in place)."""
    nan = np.nan
    for i in range(mode.shape[0]):
        m = mode[i]
        idle = not armed[i] or (landed[i] == _ON_GROUND and not latched[i])
        for k in range(3):
            pos_sp[i, k], vel_sp[i, k], acc_sp[i, k] = nan, nan, nan
        if m == _LOITER or m == _POSCTL or m == _MANUAL:
            for k in range(3):
                pos_sp[i, k], vel_sp[i, k] = hold_pos[i, k], 0.0
        elif m == _TAKEOFF:
            if idle or mode_changed[i] or in_ramp[i]:
                tko_ramp_z[i] = pos[i, 2]
            tz = tko_target[i, 2]
            climbing = not idle and (tko_ramp_z[i] < tz or in_ramp[i])
            v_climb = min(tp.mpc_tko_speed[i], math.sqrt(2.0 * TAKEOFF_DECEL_M_S2 * max(tz - tko_ramp_z[i], 0.0)))
            v_climb = max(v_climb, 0.1)
            if climbing:
                tko_ramp_z[i] = min(tko_ramp_z[i] + v_climb * dt, tz)
            pos_sp[i, 0], pos_sp[i, 1] = tko_target[i, 0], tko_target[i, 1]
            pos_sp[i, 2] = tz if idle else tko_ramp_z[i]
            vel_sp[i, 0], vel_sp[i, 1] = 0.0, 0.0
            vel_sp[i, 2] = v_climb if climbing else 0.0
        elif m == _LAND or ((m == _MISSION or m == _RTL) and nav_land[i]):
            a1, a2 = tp.mpc_land_alt1[i], tp.mpc_land_alt2[i]
            frac = min(max((pos[i, 2] - a2) / max(a1 - a2, 1e-3), 0.0), 1.0)
            v_land = tp.mpc_land_speed[i] + frac * max(tp.mpc_z_vel_max_dn[i] - tp.mpc_land_speed[i], 0.0)
            xy = land_xy if m == _LAND else nav_pos
            pos_sp[i, 0], pos_sp[i, 1] = xy[i, 0], xy[i, 1]
            vel_sp[i, 0], vel_sp[i, 1], vel_sp[i, 2] = 0.0, 0.0, -v_land
        elif m == _MISSION or m == _RTL:
            for k in range(3):
                pos_sp[i, k], vel_sp[i, k], acc_sp[i, k] = nav_pos[i, k], nav_vel[i, k], nav_acc[i, k]
        elif m == _OFFBOARD:
            for k in range(3):
                pos_sp[i, k], vel_sp[i, k], acc_sp[i, k] = s_pos[i, k], s_vel[i, k], s_acc[i, k]
        off = m == _OFFBOARD
        yaw_cmd = off and math.isfinite(s_yaw[i])
        rate_cmd = off and not yaw_cmd and math.isfinite(s_yaw_rate[i])
        y = yaw[i] if idle or (mode_changed[i] and not yaw_cmd) else yaw_sp[i]
        if yaw_cmd:
            y = s_yaw[i]
        if rate_cmd and not idle:
            y = (y + s_yaw_rate[i] * dt + np.pi) % (2 * np.pi) - np.pi
            yaw_rate_ff[i] = s_yaw_rate[i]
        else:
            yaw_rate_ff[i] = 0.0
        yaw_sp[i] = y
        w = pos_sp[i, 2] > pos[i, 2] + TAKEOFF_TRIGGER_ALT_M or vel_sp[i, 2] > TAKEOFF_TRIGGER_VEL_M_S or acc_sp[i, 2] > TAKEOFF_TRIGGER_ACC_M_S2
        want[i] = w and armed[i] and m != _LAND and m != _MANUAL and not ((m == _MISSION or m == _RTL) and nav_land[i])
