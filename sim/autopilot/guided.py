"""Ground-station guided flight for N vehicles: Hold-mode reposition (MAV_CMD_DO_REPOSITION),
the cruise speed (MAV_CMD_DO_CHANGE_SPEED) and PX4's orbit flight task (MAV_CMD_DO_ORBIT).

Reposition (PX4 navigator + auto flight task): the vehicle switches to Hold (AUTO.LOITER) and a
setpoint moves from where it is to the target along a straight line, accelerating at
MPC_ACC_HOR, at the cruise speed (the command's ground speed, else DO_CHANGE_SPEED's, else
MPC_XY_CRUISE; vertically MPC_Z_V_AUTO_UP / _DN) and braking to stop on the target, where the
vehicle then holds. A disarmed vehicle only switches to Hold (PX4's navigator ignores the
target until armed). Another mode change ends the reposition.

Orbit (FlightTaskOrbit): the vehicle first flies straight to the nearest point of the circle
at MPC_XY_CRUISE, then circles: tangential velocity v (v > 0 clockwise seen from above) plus
a radial correction (r - distance) [1/s], centripetal acceleration feed-forward v^2 / r,
altitude held. On activation r = 1 m, v = 1 m/s and the centre 1 m south of the vehicle; the
command's finite parameters replace them: radius (sign: direction) clipped to
[1, MC_ORBIT_RAD_MAX], speed (|v| < MPC_XY_VEL_MAX and v^2 < MPC_ACC_HOR r, else the task
refuses it and, as PX4's failsafe task, the vehicle holds its position), yaw behaviour
(0 front to centre, 1 initial heading, 2 uncontrolled, 3 front tangent to the circle, 4 RC:
held), centre and altitude. Reported as POSCTL sub-mode ORBIT, like PX4.

State is per vehicle; `update` runs after the flight tasks at the navigation rate and only
rewrites the setpoints of the vehicles it is flying (nothing at all when none is).
"""
from __future__ import annotations

import math

import numpy as np

from sim.autopilot.api import CommandResult, FlightMode
from sim.autopilot.commander import Commander
from sim.autopilot.params import ParamTable

_LOITER, _ORBIT = int(FlightMode.LOITER), int(FlightMode.ORBIT)
ORBIT_RADIUS_MIN_M = 1.0
YAW_FRONT_TO_CENTER, YAW_HOLD_INITIAL, YAW_UNCONTROLLED, YAW_FRONT_TANGENT, YAW_RC = range(5)


class GuidedTasks:
    """Per-vehicle reposition trajectories and orbit state; `com` is the commander whose mode,
    hold position and estimate it reads and sets."""

    def __init__(self, n: int, dt_s: float, params: ParamTable, com: Commander):
        self.n, self.dt_s, self.p, self.com = n, dt_s, params, com
        self.cruise = np.full(n, np.nan)          # DO_CHANGE_SPEED (NaN: MPC_XY_CRUISE)
        self.goto_on = np.zeros(n, dtype=bool)
        self.goto_pending = np.zeros(n, dtype=bool)   # commanded since the last update
        self.goto_speed = np.full(n, np.nan)      # the reposition's own ground speed (NaN: cruise)
        self.goto_yaw = np.full(n, np.nan)
        self.line = _Lines(n)                     # the moving setpoint of reposition / orbit approach
        self.orbit_center = np.zeros((n, 2))
        self.orbit_r = np.full(n, ORBIT_RADIUS_MIN_M)
        self.orbit_v = np.ones(n)
        self.orbit_yaw_mode = np.full(n, YAW_FRONT_TO_CENTER, dtype=np.int64)
        self.orbit_z = np.zeros(n)
        self.orbit_heading0 = np.zeros(n)
        self.orbit_ok = np.ones(n, dtype=bool)
        self.orbit_approach = np.zeros(n, dtype=bool)
        self.orbit_hold = np.zeros((n, 3))

    # --- commands ---------------------------------------------------------------------------
    def cruise_speed(self, i: int) -> float:
        c = self.cruise[i]
        return float(self.p["MPC_XY_CRUISE"][i] if c != c else c)

    def change_speed(self, i: int, speed_type: float, speed_m_s: float) -> CommandResult:
        """PX4's navigator: a speed > 0 becomes the cruise speed (ground and air speed alike, at
        most MPC_XY_VEL_MAX), anything else (-1 default, -2 'no change', NaN) restores
        MPC_XY_CRUISE. Always ACCEPTED, as PX4 acknowledges it."""
        if speed_m_s == speed_m_s and speed_m_s > 1e-6:
            self.cruise[i] = min(float(speed_m_s), float(self.p["MPC_XY_VEL_MAX"][i]))
        else:
            self.cruise[i] = np.nan
        return CommandResult.ACCEPTED

    def reposition(self, i: int, target_m, yaw_rad: float, speed_m_s: float) -> CommandResult:
        """Hold mode, flying to target_m (ENU; NaN component: where the vehicle is)."""
        com = self.com
        if not com.est.initialised:
            return CommandResult.TEMPORARILY_REJECTED
        if com.hold(i) != CommandResult.ACCEPTED:
            return CommandResult.TEMPORARILY_REJECTED
        if not com.armed[i]:
            return CommandResult.ACCEPTED              # PX4: the target waits for nothing; Hold only
        here = com.est.pos_m[i]
        tgt = np.array([here[k] if target_m[k] != target_m[k] else float(target_m[k]) for k in range(3)])
        com.hold_pos[i] = tgt
        self.goto_on[i] = self.goto_pending[i] = True
        self.goto_speed[i] = float(speed_m_s) if speed_m_s == speed_m_s and speed_m_s > 0 else np.nan
        self.goto_yaw[i] = yaw_rad
        self.line.start(i, here, tgt, com.est.vel_m_s[i])
        return CommandResult.ACCEPTED

    def orbit(self, i: int, radius_m: float, velocity_m_s: float, yaw_behaviour: float, center_m,
              alt_m: float) -> CommandResult:
        """Switch to ORBIT and apply the command (PX4's parameter rules, module docstring)."""
        com, p = self.com, self.p
        if not com.est.initialised or not com._in_air(i):
            return CommandResult.TEMPORARILY_REJECTED
        pos, yaw = com.est.pos_m[i], float(com.est.yaw_rad[i])
        if com.mode[i] != _ORBIT:                      # activation
            self.orbit_r[i], self.orbit_v[i] = ORBIT_RADIUS_MIN_M, 1.0
            self.orbit_center[i] = (pos[0], pos[1] - ORBIT_RADIUS_MIN_M)
            self.orbit_z[i] = pos[2]
            self.orbit_ok[i] = True
        v_abs, cw = abs(self.orbit_v[i]), self.orbit_v[i] > 0
        a_max, v_max = float(p["MPC_ACC_HOR"][i]), float(p["MPC_XY_VEL_MAX"][i])
        if math.isfinite(radius_m):
            cw = radius_m > 0
            r = min(max(abs(radius_m), ORBIT_RADIUS_MIN_M), float(p["MC_ORBIT_RAD_MAX"][i]))
            if not self.orbit_v[i] ** 2 < a_max * r:   # small radius before high speed
                self.orbit_v[i] = math.copysign(math.sqrt(a_max * r), self.orbit_v[i])
            self.orbit_r[i] = r
        if math.isfinite(velocity_m_s):
            v_abs = velocity_m_s
        v = v_abs * (1.0 if cw else -1.0)
        ok = abs(v) < v_max and v * v < a_max * self.orbit_r[i]
        if ok:
            self.orbit_v[i] = v
        if math.isfinite(yaw_behaviour) and 0 <= round(yaw_behaviour) <= YAW_RC:
            self.orbit_yaw_mode[i] = int(round(yaw_behaviour))
        self.orbit_heading0[i] = yaw
        if math.isfinite(center_m[0]) and math.isfinite(center_m[1]):
            self.orbit_center[i] = (center_m[0], center_m[1])
        if math.isfinite(alt_m):
            self.orbit_z[i] = alt_m
        self.orbit_ok[i] = ok
        self.orbit_hold[i] = com._stop_point(i)
        self.orbit_approach[i] = True
        self.line.active[i] = False
        com._set_mode(i, FlightMode.ORBIT)
        com.hold_pos[i] = self.orbit_hold[i]           # what Hold would keep if the task is left for it
        return CommandResult.ACCEPTED

    # --- per navigation tick ----------------------------------------------------------------
    def update(self, tasks, mode_changed: np.ndarray, pos: np.ndarray, yaw: np.ndarray) -> None:
        """Rewrite `tasks`' setpoints (pos_sp, vel_sp, acc_sp, yaw_sp, yaw_rate_ff) of the
        vehicles repositioning or orbiting."""
        mode = self.com.mode
        orbiting = mode == _ORBIT
        if not (self.goto_on.any() or orbiting.any()):
            return
        self.goto_on &= (mode == _LOITER) & ~(mode_changed & ~self.goto_pending)
        self.goto_pending[:] = False
        for i in np.flatnonzero(self.goto_on):
            i = int(i)
            speed = self.goto_speed[i]
            self._follow_line(i, tasks, self.cruise_speed(i) if speed != speed else float(speed))
            if not self.line.active[i]:
                self.goto_on[i] = False
            if self.goto_yaw[i] == self.goto_yaw[i]:
                tasks.yaw_sp[i] = self.goto_yaw[i]
        for i in np.flatnonzero(orbiting):
            self._orbit_step(int(i), tasks, pos[i], float(yaw[i]))

    def _follow_line(self, i: int, tasks, cruise_m_s: float) -> None:
        p = self.p
        pos_sp, vel_sp, acc_sp = self.line.step(i, self.dt_s, cruise_m_s, float(p["MPC_Z_V_AUTO_UP"][i]),
                                                float(p["MPC_Z_V_AUTO_DN"][i]), float(p["MPC_ACC_HOR"][i]))
        tasks.pos_sp[i], tasks.vel_sp[i], tasks.acc_sp[i] = pos_sp, vel_sp, acc_sp

    def _orbit_step(self, i: int, tasks, pos: np.ndarray, yaw: float) -> None:
        if not self.orbit_ok[i]:                       # PX4's failsafe task: stop and hold
            tasks.pos_sp[i], tasks.vel_sp[i], tasks.acc_sp[i] = self.orbit_hold[i], 0.0, np.nan
            tasks.yaw_rate_ff[i] = 0.0
            return
        c = self.orbit_center[i]
        r, v = float(self.orbit_r[i]), float(self.orbit_v[i])
        dx, dy = float(pos[0] - c[0]), float(pos[1] - c[1])
        d = math.hypot(dx, dy)
        ux, uy = (dx / d, dy / d) if d > 1e-6 else (0.0, 1.0)
        if self.orbit_approach[i]:
            if not self.line.active[i]:
                self.line.start(i, pos, np.array([c[0] + ux * r, c[1] + uy * r, self.orbit_z[i]]), np.zeros(3))
            self._follow_line(i, tasks, float(self.p["MPC_XY_CRUISE"][i]))
            tasks.yaw_rate_ff[i] = 0.0
            if not self.line.active[i]:
                self.orbit_approach[i] = False
            return
        # clockwise (v > 0) tangent in ENU is (uy, -ux); radial correction towards the radius
        tasks.pos_sp[i] = (np.nan, np.nan, self.orbit_z[i])
        tasks.vel_sp[i] = (v * uy + (r - d) * ux, -v * ux + (r - d) * uy, 0.0)
        tasks.acc_sp[i] = (-ux * v * v / r, -uy * v * v / r, np.nan)
        mode, rate = int(self.orbit_yaw_mode[i]), 0.0
        if mode == YAW_FRONT_TO_CENTER:
            tasks.yaw_sp[i], rate = math.atan2(-uy, -ux), -v / r
        elif mode == YAW_FRONT_TANGENT:
            s = 1.0 if v > 0 else -1.0
            tasks.yaw_sp[i], rate = math.atan2(-s * ux, s * uy), -v / r
        elif mode == YAW_HOLD_INITIAL:
            tasks.yaw_sp[i] = self.orbit_heading0[i]
        elif mode == YAW_UNCONTROLLED:
            tasks.yaw_sp[i] = yaw
        tasks.yaw_rate_ff[i] = rate                    # about up (ENU): clockwise is negative


class _Lines:
    """A setpoint moving along a straight line to its end (PX4's auto trajectory, without jerk
    limits): speed rises at the acceleration limit to the cruise speed and falls as
    sqrt(2 a distance) to stop exactly on the end."""

    def __init__(self, n: int):
        self.active = np.zeros(n, dtype=bool)
        self.sp = np.zeros((n, 3))
        self.end = np.zeros((n, 3))
        self.speed = np.zeros(n)

    def start(self, i: int, start: np.ndarray, end: np.ndarray, vel: np.ndarray) -> None:
        self.sp[i], self.end[i] = start, end
        d = end - start
        dist = float(np.linalg.norm(d))
        self.speed[i] = max(float(np.dot(vel, d)) / dist, 0.0) if dist > 1e-9 else 0.0
        self.active[i] = True

    def step(self, i: int, dt: float, cruise: float, v_up: float, v_dn: float, acc: float):
        """Advance by dt; returns (position, velocity, acceleration) setpoints (ENU): the
        acceleration is the feed-forward of the speed change, so the vehicle does not lag."""
        d = self.end[i] - self.sp[i]
        dist = float(np.linalg.norm(d))
        if dist < 1e-6:
            self.active[i] = False
            return self.end[i].copy(), np.zeros(3), np.zeros(3)
        u = d / dist
        lim = [cruise / max(math.hypot(u[0], u[1]), 1e-9), (v_up if u[2] > 0 else v_dn) / max(abs(u[2]), 1e-9)]
        v = min(self.speed[i] + acc * dt, min(lim), math.sqrt(2.0 * acc * dist))
        if v * dt >= dist:
            self.sp[i], self.speed[i], self.active[i] = self.end[i], 0.0, False
            return self.end[i].copy(), np.zeros(3), np.zeros(3)
        a = (v - self.speed[i]) / dt
        self.sp[i] = self.sp[i] + u * (v * dt)
        self.speed[i] = v
        return self.sp[i].copy(), u * v, u * a
