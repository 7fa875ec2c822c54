"""Setpoint generation per flight mode (PX4's flight tasks), vectorised over vehicles.

Produces position / velocity / acceleration setpoints (ENU, NaN = not set), the yaw setpoint
and yaw-rate feed-forward for the position controller, and `want_takeoff` (PX4's takeoff
trigger: a position setpoint 0.2 m above, a climb-rate setpoint above 0.3 m/s or an upward
acceleration setpoint above 0.3 m/s^2; never in LAND or MANUAL):
- LOITER / POSCTL / MANUAL: hold `hold_pos` (MANUAL has no sticks here: sticks centred);
- TAKEOFF: climb at MPC_TKO_SPEED along a ramped altitude setpoint to the takeoff target,
  slowing at TAKEOFF_DECEL_M_S2 near it;
- LAND: hold the horizontal land point, descend at MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1,
  MPC_LAND_SPEED below MPC_LAND_ALT2, interpolated between;
- OFFBOARD: the latest streamed setpoint, as is.
Yaw is held at its last value when not commanded (latched at the current heading while idle).
"""
from __future__ import annotations

import numpy as np

from sim.autopilot import kernels_nav, quat

from sim.autopilot.api import FlightMode, LandedState
from sim.autopilot.commander import Commander
from sim.autopilot.params import ParamTable

TAKEOFF_TRIGGER_ALT_M = 0.2
TAKEOFF_TRIGGER_VEL_M_S = 0.3
TAKEOFF_TRIGGER_ACC_M_S2 = 0.3
TAKEOFF_DECEL_M_S2 = 1.0      # the takeoff climb rate tapers off like a braking trajectory

# Plain ints for the vectorised comparisons (IntEnum members are slow against arrays).
_MANUAL, _POSCTL, _TAKEOFF, _LOITER, _LAND, _OFFBOARD = (int(m) for m in FlightMode)
_UNDEFINED, _ON_GROUND, _IN_AIR, _LS_TAKEOFF, _LANDING = (int(s) for s in LandedState)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class FlightTasks:
    def __init__(self, n: int, dt_s: float, params: ParamTable):
        self.n, self.dt_s, self.p = n, dt_s, params
        self.pos_sp = np.full((n, 3), np.nan)
        self.vel_sp = np.full((n, 3), np.nan)
        self.acc_sp = np.full((n, 3), np.nan)
        self.yaw_sp = np.zeros(n)
        self.yaw_rate_ff = np.zeros(n)
        self.tko_ramp_z = np.zeros(n)
        self.want_takeoff = np.zeros(n, dtype=bool)
        self._tp_version, self._tp = -1, None

    def update(self, com: Commander, pos: np.ndarray, yaw: np.ndarray, in_ramp: np.ndarray) -> None:
        """in_ramp (N,): smooth-takeoff ramp running (the altitude ramp then waits at the vehicle).
        One kernel call; `update_reference` is the numpy specification (tests compare them)."""
        p, n, s = self.p, self.n, com.stream
        if self._tp_version != p.version:
            cols = [p[k] for k in ("MPC_TKO_SPEED", "MPC_LAND_ALT1", "MPC_LAND_ALT2", "MPC_LAND_SPEED",
                                   "MPC_Z_VEL_MAX_DN")]
            cols += [np.full(n, v) for v in (TAKEOFF_DECEL_M_S2, TAKEOFF_TRIGGER_ALT_M, TAKEOFF_TRIGGER_VEL_M_S,
                                            TAKEOFF_TRIGGER_ACC_M_S2)]
            self._tp, self._tp_version = np.ascontiguousarray(np.stack(cols, axis=1)), p.version
        pos_sp, vel_sp, acc_sp = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        yaw_sp, self.yaw_rate_ff, self.want_takeoff = self.yaw_sp.copy(), np.empty(n), np.empty(n, dtype=bool)
        kernels_nav.flight_tasks(self.dt_s, com.mode, com.armed, com.landed_state, com.takeoff_latched,
                                 com.mode_changed, in_ramp, pos, yaw, com.hold_pos, com.takeoff_target, com.land_xy,
                                 s.pos, s.vel, s.acc, s.yaw, s.yaw_rate, self._tp, self.tko_ramp_z, yaw_sp,
                                 pos_sp, vel_sp, acc_sp, self.yaw_rate_ff, self.want_takeoff)
        com.mode_changed[:] = False
        self.pos_sp, self.vel_sp, self.acc_sp, self.yaw_sp = pos_sp, vel_sp, acc_sp, yaw_sp

    def update_reference(self, com: Commander, pos: np.ndarray, yaw: np.ndarray, in_ramp: np.ndarray) -> None:
        """numpy reference of `update` (same results)."""
        p, dt, n = self.p, self.dt_s, self.n
        mode = com.mode
        idle = ~com.armed | ((com.landed_state == _ON_GROUND) & ~com.takeoff_latched)
        pos_sp = np.full((n, 3), np.nan)
        vel_sp = np.full((n, 3), np.nan)
        acc_sp = np.full((n, 3), np.nan)

        hold = (mode == _LOITER) | (mode == _POSCTL) | (mode == _MANUAL)
        if hold.any():
            pos_sp[hold] = com.hold_pos[hold]
            vel_sp[hold] = 0.0

        tko = mode == _TAKEOFF
        if tko.any():        # (nothing below changes when no vehicle is in TAKEOFF)
            self._takeoff(com, pos, idle, in_ramp, tko, pos_sp, vel_sp)

        land = mode == _LAND
        if land.any():
            self._land(com, pos, land, pos_sp, vel_sp)

        off = mode == _OFFBOARD
        s = com.stream
        if off.all():
            pos_sp, vel_sp, acc_sp = s.pos.copy(), s.vel.copy(), s.acc.copy()
        elif off.any():
            pos_sp[off], vel_sp[off], acc_sp[off] = s.pos[off], s.vel[off], s.acc[off]

        # Yaw: offboard yaw, else integrate the offboard yaw rate, else hold.
        yaw_cmd = off & np.isfinite(s.yaw)
        rate_cmd = off & ~yaw_cmd & np.isfinite(s.yaw_rate)
        keep = idle | (com.mode_changed & ~yaw_cmd)
        y = np.where(keep, yaw, self.yaw_sp)
        y = np.where(yaw_cmd, s.yaw, y)
        y = np.where(rate_cmd & ~idle, _wrap(y + s.yaw_rate * dt), y)
        self.yaw_sp = y
        self.yaw_rate_ff = np.where(rate_cmd & ~idle, s.yaw_rate, 0.0)
        com.mode_changed[:] = False

        # PX4 takeoff trigger (only matters while idle on the ground).
        want = (pos_sp[:, 2] > pos[:, 2] + TAKEOFF_TRIGGER_ALT_M) | (vel_sp[:, 2] > TAKEOFF_TRIGGER_VEL_M_S) \
            | (acc_sp[:, 2] > TAKEOFF_TRIGGER_ACC_M_S2)
        self.want_takeoff = want & com.armed & (mode != _LAND) & (mode != _MANUAL)
        self.pos_sp, self.vel_sp, self.acc_sp = pos_sp, vel_sp, acc_sp

    def _takeoff(self, com, pos, idle, in_ramp, tko, pos_sp, vel_sp) -> None:
        """TAKEOFF setpoints (altitude ramp at MPC_TKO_SPEED towards the target), in place."""
        p, dt = self.p, self.dt_s
        restart = tko & (idle | com.mode_changed | in_ramp)
        self.tko_ramp_z = np.where(restart, pos[:, 2], self.tko_ramp_z)
        target_z = com.takeoff_target[:, 2]
        climbing = tko & ~idle & ((self.tko_ramp_z < target_z) | in_ramp)
        v_climb = np.minimum(p["MPC_TKO_SPEED"],
                             np.sqrt(2.0 * TAKEOFF_DECEL_M_S2 * np.maximum(target_z - self.tko_ramp_z, 0.0)))
        v_climb = np.maximum(v_climb, 0.1)
        self.tko_ramp_z = np.where(climbing, np.minimum(self.tko_ramp_z + v_climb * dt, target_z),
                                   self.tko_ramp_z)
        pos_sp[tko, :2] = com.takeoff_target[tko, :2]
        # While idle on the ground the altitude setpoint is the target itself: that is what
        # triggers the takeoff (PX4: setpoint above the vehicle).
        pos_sp[tko, 2] = np.where(idle[tko], target_z[tko], self.tko_ramp_z[tko])
        vel_sp[tko, :2] = 0.0
        vel_sp[tko, 2] = np.where(climbing[tko], v_climb[tko], 0.0)

    def _land(self, com, pos, land, pos_sp, vel_sp) -> None:
        """LAND setpoints (MPC_LAND_SPEED below MPC_LAND_ALT2, faster above), in place."""
        p = self.p
        alt = pos[:, 2]
        a1, a2 = p["MPC_LAND_ALT1"], p["MPC_LAND_ALT2"]
        frac = quat.clip((alt - a2) / np.maximum(a1 - a2, 1e-3), 0.0, 1.0)
        v_land = p["MPC_LAND_SPEED"] + frac * np.maximum(p["MPC_Z_VEL_MAX_DN"] - p["MPC_LAND_SPEED"], 0.0)
        pos_sp[land, :2] = com.land_xy[land]
        vel_sp[land, :2] = 0.0
        vel_sp[land, 2] = -v_land[land]
