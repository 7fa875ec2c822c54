"""PX4's navigator for N vehicles: AUTO.MISSION, AUTO.RTL and the geofence (navigator_main.cpp,
mission.cpp, rtl.cpp, geofence.cpp).

The MAVLink endpoint hands each vehicle its mission, fence and rally points in the local ENU
frame (`VehicleNav`, from `Navigator.vehicle(i)`); the bank runs `update` at the navigation
rate after the commander. For a vehicle in MISSION or RTL the navigator moves a setpoint
("carrot") toward the current target along a straight line, speed limited by MPC_XY_CRUISE /
MPC_Z_V_AUTO_UP/DN (MPC_TKO_SPEED while taking off) and accelerating / braking at MPC_ACC_HOR,
and publishes it with its velocity and acceleration as feed-forward (`pos_sp`, `vel_sp`, `acc_sp`); `land` (N,) marks a
vehicle whose flight task is the landing descent (the LAND mode task, at `pos_sp`'s x, y).

Items: NAV_WAYPOINT (param1 hold s, param2 acceptance radius, else NAV_ACC_RAD), NAV_LOITER_TIME,
NAV_LOITER_UNLIM, NAV_DELAY (param1 s), NAV_TAKEOFF (vertical climb), NAV_LAND (fly over the
point, then descend and land), NAV_RETURN_TO_LAUNCH (switches to RTL), DO_CHANGE_SPEED (param2
m/s), DO_LAND_START (marker). A position item counts as reached when the carrot is there and the
vehicle is within its acceptance radius horizontally and NAV_MC_ALT_RAD vertically, then after
its hold time. Started on the ground, a mission first climbs to max(MIS_TAKEOFF_ALT, the item's
altitude) as PX4 inserts a take-off. The end of a mission (not a land) is Hold.
RTL (RTL_TYPE 0): to the closest of home and the rally points, climbing first to RTL_RETURN_ALT
if lower, then descending to RTL_DESCEND_ALT, waiting RTL_LAND_DELAY (-1: for ever) and landing.
Geofence: each navigation tick while flying, the position (GF_PREDICT: the braking point at
MPC_ACC_HOR) is checked; on the transition into breach GF_ACTION acts once (warning, hold
unless already holding, return, terminate = forced disarm, land), with a STATUSTEXT.
"""
from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from sim.autopilot.api import CommandResult, FlightMode, LandedState
from sim.autopilot.commander import SEV_CRITICAL, SEV_INFO, SEV_WARNING, Commander
from sim.autopilot.geofence import Geofence, breach
from sim.autopilot.params import ParamTable

_MISSION, _RTL, _LOITER = int(FlightMode.MISSION), int(FlightMode.RTL), int(FlightMode.LOITER)
_NAN3 = (math.nan, math.nan, math.nan)


class NavCmd(enum.IntEnum):
    """The MAV_CMD values of the mission items the navigator executes."""
    WAYPOINT = 16
    LOITER_UNLIM = 17
    LOITER_TIME = 19
    RETURN_TO_LAUNCH = 20
    LAND = 21
    TAKEOFF = 22
    DELAY = 93
    DO_CHANGE_SPEED = 178
    DO_LAND_START = 189


POSITION_ITEMS = frozenset((NavCmd.WAYPOINT, NavCmd.LOITER_UNLIM, NavCmd.LOITER_TIME, NavCmd.LAND, NavCmd.TAKEOFF))


@dataclass(frozen=True)
class NavItem:
    """One mission item in the local frame: its MAV_CMD, position ENU metres from home (NaN x/y:
    where the vehicle is; NaN z: its altitude) and param1..4 as sent."""
    command: int
    pos_m: tuple[float, float, float] = _NAN3
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


class _Phase(enum.IntEnum):
    IDLE = 0          # nothing to fly (finished / not engaged)
    GOTO = 1          # carrot to `target`
    HOLD = 2          # at the target, waiting `hold_until`
    LAND = 3          # landing descent at target x, y
    DONE = 4          # mission finished (on the ground or LOITER_UNLIM): keep the last setpoint


_RTL_CLIMB, _RTL_RETURN, _RTL_DESCEND, _RTL_WAIT, _RTL_LAND = range(5)


@dataclass
class _State:
    items: list = field(default_factory=list)
    current: int = 0
    finished: bool = False
    fence: Geofence = field(default_factory=Geofence)
    rally_m: list = field(default_factory=list)        # [(x, y, z)]
    reached: deque = field(default_factory=lambda: deque(maxlen=64))   # seqs to report (MISSION_ITEM_REACHED)
    last_reached: int = -1
    # execution
    phase: int = _Phase.IDLE
    target: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    carrot: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    speed: float = 0.0
    hold_until: float = math.inf
    acc_rad_m: float = 1.0
    takeoff_climb: bool = False       # climbing vertically (take-off item or the inserted take-off)
    cruise_m_s: float = math.nan      # DO_CHANGE_SPEED (NaN: MPC_XY_CRUISE)
    rtl_phase: int = -1
    rtl_dest: tuple = (0.0, 0.0)
    rtl_alt: float = 0.0
    fence_breached: bool = False


class VehicleNav:
    """One vehicle's navigator data as the MAVLink mission protocol sees it (ENU items)."""

    def __init__(self, nav: "Navigator", i: int):
        self._nav, self.i = nav, i
        self._s: _State = nav.state[i]

    def set_mission(self, items: list[NavItem], current: int = 0) -> None:
        """Replace the mission (an active one continues at `current`)."""
        s = self._s
        s.items, s.current, s.finished, s.last_reached = list(items), max(0, min(current, max(len(items) - 1, 0))), False, -1
        s.cruise_m_s = math.nan
        if self._nav.com.mode[self.i] == _MISSION:
            if items:
                self._nav.load_item(self.i)
            else:
                self._nav.com.hold(self.i)

    def set_fence(self, fence: Geofence) -> None:
        self._s.fence, self._s.fence_breached = fence, False
        self._nav.fence_changed()

    def set_rally(self, points_m: list[tuple[float, float, float]]) -> None:
        self._s.rally_m = list(points_m)

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT: False if seq is not in the mission."""
        s = self._s
        if not 0 <= seq < len(s.items):
            return False
        s.current, s.finished = seq, False
        if self._nav.com.mode[self.i] == _MISSION:
            self._nav.load_item(self.i)
        return True

    @property
    def current(self) -> int:
        return self._s.current

    @property
    def count(self) -> int:
        return len(self._s.items)

    @property
    def mission_state(self) -> int:
        """MISSION_STATE (MAVLink): 1 no mission, 2 not started, 3 active, 4 paused, 5 complete."""
        s = self._s
        if not s.items:
            return 1
        if s.finished:
            return 5
        if s.last_reached < 0 and s.phase == _Phase.IDLE:
            return 2
        return 3 if self._nav.com.mode[self.i] == _MISSION else 4

    def pop_reached(self) -> list[int]:
        out = list(self._s.reached)
        self._s.reached.clear()
        return out


class Navigator:
    """State per vehicle (`state[i]`) and the published setpoints `pos_sp`, `vel_sp`, `acc_sp` (N, 3) and
    `land` (N,) bool, valid for vehicles in MISSION or RTL."""

    def __init__(self, n: int, params: ParamTable, commander: Commander):
        self.n, self.p, self.com = n, params, commander
        self.state = [_State() for _ in range(n)]
        self.pos_sp = np.full((n, 3), np.nan)
        self.vel_sp = np.zeros((n, 3))
        self.acc_sp = np.zeros((n, 3))
        self.land = np.zeros(n, dtype=bool)
        self._fenced: set[int] = set()
        self.t_s = 0.0

    def vehicle(self, i: int) -> VehicleNav:
        return VehicleNav(self, i)

    def _say(self, i: int, severity: int, text: str) -> None:
        self.com.status_text[i].append((severity, text))

    def _par(self, name: str, i: int) -> float:
        return float(self.p[name][i])

    # --- mode entry (Commander.set_mode delegates MISSION / RTL here) -------------------------
    def engage(self, i: int, mode: FlightMode) -> CommandResult:
        com = self.com
        if not com.est.initialised:
            return CommandResult.TEMPORARILY_REJECTED
        if mode == FlightMode.MISSION:
            s = self.state[i]
            if not s.items:
                self._say(i, SEV_CRITICAL, "Mode not available: no valid mission")
                return CommandResult.DENIED
            if s.finished:
                s.current, s.finished, s.last_reached = 0, False, -1
            com.enter_mode(i, FlightMode.MISSION)
            s.carrot, s.speed = list(com.est.pos_m[i]), 0.0
            self.load_item(i)
            return CommandResult.ACCEPTED
        if mode == FlightMode.RTL:
            if not com.flying()[i]:
                self._say(i, SEV_CRITICAL, "Return mode not available: landed")
                return CommandResult.DENIED
            self._start_rtl(i)
            return CommandResult.ACCEPTED
        return CommandResult.UNSUPPORTED

    # --- mission -------------------------------------------------------------------------------
    def load_item(self, i: int) -> None:
        """Set up the current item (non-position items are done at once, in order)."""
        s, com = self.state[i], self.com
        pos = com.est.pos_m[i]
        while s.current < len(s.items):
            it = s.items[s.current]
            cmd = it.command
            if cmd == NavCmd.DO_CHANGE_SPEED:
                if math.isfinite(it.params[1]) and it.params[1] > 0:
                    s.cruise_m_s = float(it.params[1])
                self._reached(i)
                continue
            if cmd == NavCmd.DO_LAND_START:
                self._reached(i)
                continue
            if cmd == NavCmd.RETURN_TO_LAUNCH:
                self._reached(i)
                s.finished = True
                self._start_rtl(i)
                return
            break
        if s.current >= len(s.items):
            self._finish(i)
            return
        it = s.items[s.current]
        x, y, z = it.pos_m
        x = pos[0] if math.isnan(x) else x
        y = pos[1] if math.isnan(y) else y
        z = pos[2] if math.isnan(z) else z
        s.takeoff_climb, s.hold_until = False, math.inf
        rad = it.params[1] if it.command == NavCmd.WAYPOINT else 0.0
        s.acc_rad_m = rad if math.isfinite(rad) and rad > 0 else self._par("NAV_ACC_RAD", i)
        on_ground = not com.flying()[i]
        if it.command == NavCmd.DELAY:
            s.target, s.phase = list(s.carrot), _Phase.HOLD
            s.hold_until = self.t_s + max(float(it.params[0]), 0.0) if math.isfinite(it.params[0]) else self.t_s
            return
        if it.command == NavCmd.TAKEOFF:
            s.target, s.takeoff_climb = [pos[0], pos[1], max(z, pos[2])], True
        elif on_ground:
            # PX4 inserts a take-off before the first position item of a mission started landed
            alt = max(self._par("MIS_TAKEOFF_ALT", i), z if it.command != NavCmd.LAND else 0.0)
            s.target, s.takeoff_climb = [pos[0], pos[1], alt], True
            s.phase = _Phase.GOTO
            return
        elif it.command == NavCmd.LAND:
            s.target = [x, y, pos[2]]                      # over the land point first
        else:
            s.target = [x, y, z]
        s.phase = _Phase.GOTO

    def _reached(self, i: int) -> None:
        s = self.state[i]
        s.reached.append(s.current)
        s.last_reached = s.current
        s.current += 1

    def _finish(self, i: int) -> None:
        s = self.state[i]
        s.current = max(len(s.items) - 1, 0)
        s.finished, s.phase = True, _Phase.IDLE
        self._say(i, SEV_INFO, "Mission finished")
        if self.com.flying()[i]:
            self.com.hold(i)

    def _step_mission(self, i: int, pos: np.ndarray) -> None:
        s, com = self.state[i], self.com
        if s.phase == _Phase.GOTO:
            arrived = self._move(i, pos)
            if not arrived:
                return
            if s.takeoff_climb:
                ok = abs(pos[2] - s.target[2]) < self._par("NAV_MC_ALT_RAD", i)
                if not ok:
                    return
                it = s.items[s.current]
                if it.command != NavCmd.TAKEOFF:     # the inserted take-off is done: now the item
                    s.takeoff_climb = False
                    self.load_item(i)
                    return
                self._reached(i)
                self.load_item(i)
                return
            if not self._within(i, pos, s.target):
                return
            it = s.items[s.current]
            if it.command == NavCmd.LAND:
                s.phase = _Phase.LAND
                return
            if it.command == NavCmd.LOITER_UNLIM:
                self._reached(i)
                s.current -= 1
                s.phase = _Phase.DONE
                return
            hold = it.params[0] if it.command in (NavCmd.WAYPOINT, NavCmd.LOITER_TIME) else 0.0
            s.hold_until = self.t_s + (max(float(hold), 0.0) if math.isfinite(hold) else 0.0)
            s.phase = _Phase.HOLD
        if s.phase == _Phase.HOLD:
            self._publish(i, s.carrot, (0.0, 0.0, 0.0))
            if self.t_s + 1e-9 >= s.hold_until:
                self._reached(i)
                self.load_item(i)
            return
        if s.phase == _Phase.LAND:
            self._publish_land(i, s.target)
            if com.landed_state[i] == LandedState.ON_GROUND:
                self._reached(i)
                s.current -= 1
                s.finished, s.phase = True, _Phase.DONE
                self._say(i, SEV_INFO, "Mission finished, landed")
            return
        if s.phase == _Phase.DONE:
            if s.finished:
                self._publish_land(i, s.target)       # landed: stay down (no new take-off)
            else:
                self._publish(i, s.carrot, (0.0, 0.0, 0.0))
            return
        self._publish(i, s.carrot, (0.0, 0.0, 0.0))

    # --- RTL -----------------------------------------------------------------------------------
    def _start_rtl(self, i: int) -> None:
        s, com = self.state[i], self.com
        pos = com.est.pos_m[i]
        dests = [(0.0, 0.0)] + [(r[0], r[1]) for r in s.rally_m]
        s.rtl_dest = min(dests, key=lambda d: math.hypot(d[0] - pos[0], d[1] - pos[1]))
        s.rtl_alt = max(float(pos[2]), self._par("RTL_RETURN_ALT", i))
        s.carrot, s.speed = list(pos), 0.0
        s.takeoff_climb, s.acc_rad_m = False, self._par("NAV_ACC_RAD", i)
        s.rtl_phase, s.target = _RTL_CLIMB, [float(pos[0]), float(pos[1]), s.rtl_alt]
        com.enter_mode(i, FlightMode.RTL)
        self._say(i, SEV_INFO, f"RTL: start return at {s.rtl_alt:.0f} m above home")

    def _step_rtl(self, i: int, pos: np.ndarray) -> None:
        s, com = self.state[i], self.com
        if s.rtl_phase == _RTL_LAND:
            self._publish_land(i, s.target)
            return
        if s.rtl_phase == _RTL_WAIT:
            self._publish(i, s.carrot, (0.0, 0.0, 0.0))
            if self.t_s + 1e-9 >= s.hold_until:
                s.rtl_phase = _RTL_LAND
                self._say(i, SEV_INFO, "RTL: land at destination")
            return
        if not self._move(i, pos):
            return
        if s.rtl_phase == _RTL_CLIMB:
            if abs(pos[2] - s.target[2]) < self._par("NAV_MC_ALT_RAD", i):
                s.rtl_phase, s.target = _RTL_RETURN, [s.rtl_dest[0], s.rtl_dest[1], s.rtl_alt]
            return
        if s.rtl_phase == _RTL_RETURN:
            if self._within(i, pos, s.target):
                descend = self._par("RTL_DESCEND_ALT", i)
                s.rtl_phase = _RTL_DESCEND
                s.target = [s.rtl_dest[0], s.rtl_dest[1], min(s.rtl_alt, descend)]
            return
        if s.rtl_phase == _RTL_DESCEND and abs(pos[2] - s.target[2]) < self._par("NAV_MC_ALT_RAD", i):
            delay = self._par("RTL_LAND_DELAY", i)
            s.rtl_phase, s.hold_until = _RTL_WAIT, (math.inf if delay < 0 else self.t_s + delay)

    # --- carrot --------------------------------------------------------------------------------
    def _move(self, i: int, pos: np.ndarray) -> bool:
        """Advance the carrot toward the target; True once it is there."""
        s = self.state[i]
        c, t = s.carrot, s.target
        d = [t[0] - c[0], t[1] - c[1], t[2] - c[2]]
        dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        dt = self.com_dt
        if not self.com.armed[i]:
            s.carrot, s.speed = list(pos), 0.0              # wait for arming where the vehicle is
            self._publish(i, s.carrot, (0.0, 0.0, 0.0))
            return False
        if dist < 1e-6:
            s.speed = 0.0
            self._publish(i, t, (0.0, 0.0, 0.0))
            return True
        u = [k / dist for k in d]
        hor = math.hypot(u[0], u[1])
        cruise = s.cruise_m_s if math.isfinite(s.cruise_m_s) else self._par("MPC_XY_CRUISE", i)
        if u[2] > 0:
            vz = self._par("MPC_TKO_SPEED", i) if s.takeoff_climb else self._par("MPC_Z_V_AUTO_UP", i)
        else:
            vz = self._par("MPC_Z_V_AUTO_DN", i)
        v_lim = min(cruise / hor if hor > 1e-9 else math.inf, vz / abs(u[2]) if abs(u[2]) > 1e-9 else math.inf)
        acc = self._par("MPC_ACC_HOR", i)
        v = min(s.speed + acc * dt, v_lim, math.sqrt(2.0 * acc * dist))
        step = v * dt
        if step >= dist:
            s.carrot, s.speed = list(t), 0.0
            self._publish(i, t, (0.0, 0.0, 0.0))
            return True
        a = (v - s.speed) / dt                             # along the line: the carrot's acceleration
        s.carrot = [c[k] + u[k] * step for k in range(3)]
        s.speed = v
        self._publish(i, s.carrot, (u[0] * v, u[1] * v, u[2] * v), (u[0] * a, u[1] * a, u[2] * a))
        return False

    def _within(self, i: int, pos: np.ndarray, target) -> bool:
        s = self.state[i]
        return (math.hypot(pos[0] - target[0], pos[1] - target[1]) < s.acc_rad_m
                and abs(pos[2] - target[2]) < self._par("NAV_MC_ALT_RAD", i))

    def _publish(self, i: int, p, v, a=(0.0, 0.0, 0.0)) -> None:
        self.pos_sp[i] = p
        self.vel_sp[i] = v
        self.acc_sp[i] = a
        self.land[i] = False

    def _publish_land(self, i: int, target) -> None:
        self.pos_sp[i] = (target[0], target[1], math.nan)
        self.vel_sp[i] = (0.0, 0.0, math.nan)
        self.acc_sp[i] = (0.0, 0.0, 0.0)
        self.land[i] = True

    # --- geofence ------------------------------------------------------------------------------
    def _check_fence(self, i: int, pos: np.ndarray, vel: np.ndarray) -> None:
        s, com = self.state[i], self.com
        if not com.flying()[i]:
            s.fence_breached = False
            return
        x, y = float(pos[0]), float(pos[1])
        if self._par("GF_PREDICT", i) >= 0.5:
            v = math.hypot(vel[0], vel[1])
            k = v / (2.0 * self._par("MPC_ACC_HOR", i))
            x, y = x + vel[0] * k, y + vel[1] * k
        why = breach(s.fence, x, y, float(pos[2]), self._par("GF_MAX_HOR_DIST", i), self._par("GF_MAX_VER_DIST", i))
        if why is None:
            s.fence_breached = False
            return
        if s.fence_breached:
            return
        s.fence_breached = True
        act = int(self._par("GF_ACTION", i))
        if act == 0:
            return
        self._say(i, SEV_CRITICAL if act > 1 else SEV_WARNING, why)
        if act == 2:
            if com.mode[i] != _LOITER:                 # already holding: the hold point stays
                com.hold(i)
        elif act == 3:
            if com.mode[i] != _RTL:
                self._start_rtl(i)
        elif act == 4:
            com.disarm(i, force=True, reason="geofence flight termination")
        elif act == 5:
            com.land(i)

    def fence_changed(self) -> None:
        self._fenced = {i for i, s in enumerate(self.state) if s.fence.areas}

    # --- per tick ------------------------------------------------------------------------------
    def update(self, t_s: float, dt_s: float, pos: np.ndarray, vel: np.ndarray, auto: bool = True) -> None:
        """Navigation-rate step: setpoints of the vehicles in MISSION / RTL, then the fence.
        auto False: the caller knows no vehicle is in MISSION or RTL (the mode scan is skipped)."""
        self.t_s, self.com_dt = float(t_s), float(dt_s)
        mode = self.com.mode
        if auto:
            for i in np.flatnonzero((mode == _MISSION) | (mode == _RTL)):
                i = int(i)
                if mode[i] == _MISSION:
                    self._step_mission(i, pos[i])
                else:
                    self._step_rtl(i, pos[i])
        p = self.p
        if p.version != self._gf_version:
            self._gf_limits = np.flatnonzero((p["GF_MAX_HOR_DIST"] > 0) | (p["GF_MAX_VER_DIST"] > 0))
            self._gf_version = p.version
        if self._fenced or self._gf_limits.size:
            for i in self._fenced.union(int(k) for k in self._gf_limits):
                self._check_fence(i, pos[i], vel[i])

    _gf_version, _gf_limits, com_dt = -1, np.zeros(0, dtype=np.int64), 0.01
