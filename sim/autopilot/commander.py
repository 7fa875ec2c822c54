"""PX4-style commander for N vehicles: arming, flight modes, takeoff/land/hold/offboard
transitions, offboard-loss failsafe, land detector and auto-disarm.

Per-vehicle commands (called by the MAVLink endpoint) return MAV_RESULT values and follow what
PX4 accepts or denies (see docs/AUTOPILOT.md for the table). The per-tick work (`tick`) is
vectorised: failsafe timers, the land detector and the auto-disarm timers run on arrays (one
compiled step, `land_detector`, at the navigation rate).
"""
from __future__ import annotations

import math
from collections import deque
from typing import Callable, NamedTuple

import numpy as np

from protocol.jit_cache import refresh_if_stale
from sim.autopilot import api
from sim.autopilot.api import CommandResult, FlightMode, LandedState, OffboardAttitude, OffboardSetpoint
from sim.autopilot.estimator import StateEstimator
from sim.autopilot.jit import njit
from sim.autopilot.offboard_attitude import AttitudeStream
from sim.autopilot.params import ParamTable

refresh_if_stale(__file__, api.__file__)        # the mode / landed-state values compiled in

# MAV_SEVERITY values for STATUSTEXT
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6
OFFBOARD_MIN_RATE_HZ = 2.0   # PX4: the stream must run at > 2 Hz before OFFBOARD can be engaged


# Plain ints for the vectorised comparisons (IntEnum members are slow against arrays).
_MANUAL, _POSCTL, _TAKEOFF, _LOITER, _LAND, _OFFBOARD, _MISSION, _RTL = (int(FlightMode[k]) for k in (
    "MANUAL", "POSCTL", "TAKEOFF", "LOITER", "LAND", "OFFBOARD", "MISSION", "RTL"))
_UNDEFINED, _ON_GROUND, _IN_AIR, _LS_TAKEOFF, _LANDING = (int(s) for s in LandedState)


_INF = (math.inf, -math.inf)


class OffboardStream:
    """Latest offboard setpoint per vehicle (ENU, NaN = not set) and its arrival timing."""

    def __init__(self, n: int):
        self.pos = np.full((n, 3), np.nan)
        self.vel = np.full((n, 3), np.nan)
        self.acc = np.full((n, 3), np.nan)
        self.yaw = np.full(n, np.nan)
        self.yaw_rate = np.full(n, np.nan)
        self.t_last = np.full(n, -np.inf)
        self.interval = np.full(n, np.inf)
        self.count = np.zeros(n, dtype=np.int64)
        self.att = AttitudeStream(n)    # SET_ATTITUDE_TARGET: the latest one wins over a position setpoint

    def _arrived(self, i: int, t_s: float) -> None:
        if self.count[i] > 0:
            self.interval[i] = t_s - self.t_last[i]
        self.t_last[i] = t_s
        self.count[i] += 1

    def record_attitude(self, i: int, sp: OffboardAttitude, t_s: float) -> CommandResult:
        """An attitude / body-rate setpoint (sim.autopilot.offboard_attitude): keeps the stream
        alive like any offboard setpoint and replaces the position setpoint while it is newest."""
        result = self.att.record(i, sp)
        if result == CommandResult.ACCEPTED:
            self.pos[i], self.vel[i], self.acc[i] = np.nan, np.nan, 0.0   # position control idles at hover
            self.yaw[i], self.yaw_rate[i] = np.nan, np.nan
            self._arrived(i, t_s)
        return result

    def record(self, i: int, sp: OffboardSetpoint, t_s: float) -> CommandResult:
        p, v, a = sp.position_m, sp.velocity_m_s, sp.acceleration_m_s2
        if type(p) is tuple and type(v) is tuple and type(a) is tuple and len(p) == len(v) == len(a) == 3:
            # the endpoint's setpoints (tuples of 3): plain floats, no numpy per call
            try:
                lin = [float(c) for c in p + v + a]
                yaw, yaw_rate = float(sp.yaw_rad), float(sp.yaw_rate_rad_s)
            except (TypeError, ValueError):
                return CommandResult.DENIED
            if (math.inf in lin or -math.inf in lin or yaw in _INF or yaw_rate in _INF
                    or not [c for c in lin if c == c]):
                return CommandResult.DENIED    # nothing usable: PX4 ignores such a setpoint
            pos, vel, acc = lin[0:3], lin[3:6], lin[6:9]
        else:
            try:
                pos = np.asarray(sp.position_m, dtype=float).reshape(3)
                vel = np.asarray(sp.velocity_m_s, dtype=float).reshape(3)
                acc = np.asarray(sp.acceleration_m_s2, dtype=float).reshape(3)
                yaw, yaw_rate = float(sp.yaw_rad), float(sp.yaw_rate_rad_s)
            except (TypeError, ValueError):
                return CommandResult.DENIED
            vals = np.concatenate([pos, vel, acc, [yaw, yaw_rate]])
            if np.any(np.isinf(vals)) or np.all(np.isnan(vals[:9])):
                return CommandResult.DENIED    # nothing usable: PX4 ignores such a setpoint
        self.pos[i], self.vel[i], self.acc[i] = pos, vel, acc
        self.yaw[i], self.yaw_rate[i] = yaw, yaw_rate
        self.att.kind[i] = 0
        self._arrived(i, t_s)
        return CommandResult.ACCEPTED

    def available(self, i: int, now_s: float, loss_timeout_s: float) -> bool:
        """Stream alive: >= 2 setpoints, arriving at >= 2 Hz, the last one recent."""
        window = min(1.0 / OFFBOARD_MIN_RATE_HZ, loss_timeout_s) if loss_timeout_s > 0 else 1.0 / OFFBOARD_MIN_RATE_HZ
        return bool(self.count[i] >= 2 and self.interval[i] <= 1.0 / OFFBOARD_MIN_RATE_HZ + 1e-9
                    and now_s - self.t_last[i] <= window + 1e-9)


class LandDetectorParams(NamedTuple):
    """(N,) arrays: PX4 parameters by their lower-case names (LNDMC_ROT_MAX in rad/s)."""
    mpc_thr_min: np.ndarray
    lndmc_z_vel_max: np.ndarray
    lndmc_xy_vel_max: np.ndarray
    lndmc_rot_max_rad_s: np.ndarray
    mpc_tko_ramp_t: np.ndarray
    lndmc_trig_time: np.ndarray
    nav_mc_alt_rad: np.ndarray
    com_disarm_land: np.ndarray
    com_disarm_prflt: np.ndarray

    @classmethod
    def from_table(cls, p: ParamTable) -> "LandDetectorParams":
        return cls(*(np.radians(p["LNDMC_ROT_MAX"]) if f == "lndmc_rot_max_rad_s" else p[f.upper()]
                     for f in cls._fields))


class Commander:
    """Per-vehicle state arrays (mode, armed, landed_state, failsafe, the takeoff state machine,
    hold / takeoff / land targets) and the offboard `stream`; `estimator` is read for the
    position estimate (pos_m, vel_m_s, rates_rad_s, initialised)."""

    def __init__(self, n: int, params: ParamTable, estimator: StateEstimator):
        self.n, self.p, self.est = n, params, estimator
        self.mode = np.full(n, int(FlightMode.MANUAL), dtype=np.int64)
        self.armed = np.zeros(n, dtype=bool)
        self.landed_state = np.full(n, int(LandedState.ON_GROUND), dtype=np.int64)
        self.failsafe = np.zeros(n, dtype=bool)
        self.has_flown = np.zeros(n, dtype=bool)         # took off since arming
        self.takeoff_latched = np.zeros(n, dtype=bool)   # PX4 takeoff state machine: flight
        self.ground_t = np.zeros(n)                      # when it was last found on the ground
        self.takeoff_t = np.full(n, -np.inf)             # when the takeoff (ramp) started
        self.ground_contact = np.zeros(n, dtype=bool)    # land detector stage 1 (HTE stops)
        self.failsafe_t = np.full(n, np.nan)             # autopilot time of the last failsafe
        self._land_cond_since = np.full(n, np.nan)
        self.hold_pos = np.zeros((n, 3))
        self.takeoff_target = np.zeros((n, 3))
        self.land_xy = np.zeros((n, 2))
        self.mode_changed = np.zeros(n, dtype=bool)      # set by commands, read by flight tasks
        self.stream = OffboardStream(n)
        self.t_s = 0.0
        self.status_text: list[deque] = [deque(maxlen=32) for _ in range(n)]
        self.last_text: list[str] = [""] * n
        self._cp_version, self._cp = -1, None
        # MISSION / RTL are the navigator's (sim/autopilot/navigator.py): set by the bank
        self.auto_modes: Callable[[int, FlightMode], CommandResult] | None = None
        self._loss_checked_t = math.nan
        self._lost = np.zeros(n, dtype=bool)             # offboard_lost's output buffer

    # --- helpers ---------------------------------------------------------------------------
    def _say(self, i: int, severity: int, text: str) -> None:
        self.status_text[i].append((severity, text))
        self.last_text[i] = text

    def _set_mode(self, i: int, mode: FlightMode) -> None:
        self.mode[i] = int(mode)
        self.failsafe[i] = False
        self.mode_changed[i] = True

    def enter_mode(self, i: int, mode: FlightMode) -> None:
        """Switch to `mode` (the navigator's entry into MISSION / RTL, after its own checks)."""
        self._set_mode(i, mode)

    def _stop_point(self, i: int) -> np.ndarray:
        """Where the vehicle comes to rest braking at MPC_ACC_HOR_MAX (hold/land position)."""
        pos = self.est.pos_m[i].copy()
        v = self.est.vel_m_s[i, :2]
        a = self.p["MPC_ACC_HOR_MAX"][i]
        pos[:2] += v * np.linalg.norm(v) / (2.0 * a)
        return pos

    def _in_air(self, i: int) -> bool:
        return self.armed[i] and self.landed_state[i] != LandedState.ON_GROUND

    # --- published state (N,) -------------------------------------------------------------
    def flying(self) -> np.ndarray:
        """Armed and not on the ground."""
        out = np.empty(self.n, dtype=bool)
        flying_mask(self.armed, self.landed_state, out)
        return out

    def idle(self) -> np.ndarray:
        """Motors at idle, controllers reset: disarmed, or on the ground before the takeoff trigger."""
        out = np.empty(self.n, dtype=bool)
        idle_mask(self.armed, self.landed_state, self.takeoff_latched, out)
        return out

    def in_takeoff_ramp(self) -> np.ndarray:
        """The smooth-takeoff ramp is running (MPC_TKO_RAMP_T since the takeoff trigger)."""
        out = np.empty(self.n, dtype=bool)
        ramp_mask(self.takeoff_latched, self.t_s, self.takeoff_t, self.p["MPC_TKO_RAMP_T"], out)
        return out

    def take_mode_changed(self) -> np.ndarray:
        """Who changed mode since the last call (then cleared): the flight tasks re-latch yaw and
        restart the takeoff ramp there."""
        changed = self.mode_changed.copy()
        self.mode_changed[:] = False
        return changed

    # --- commands (per vehicle) ------------------------------------------------------------
    def prearm_failure(self, i: int) -> str | None:
        """Why arming would be denied now (PX4 preflight/arming checks), None if armable."""
        if not self.est.initialised:
            return "Arming denied: no position estimate"
        if self.landed_state[i] != LandedState.ON_GROUND:
            return "Arming denied: vehicle not landed"
        if self.mode[i] == FlightMode.OFFBOARD and not self.offboard_available(i):
            return "Arming denied: offboard signal lost"
        return None

    def armable(self, i: int) -> bool:
        """Armed already, or arm() would be accepted (SYS_STATUS PREARM_CHECK health bit)."""
        return bool(self.armed[i]) or self.prearm_failure(i) is None

    def pop_status_text(self, i: int) -> list[tuple[int, str]]:
        """STATUSTEXT messages (MAV_SEVERITY, text) queued since the last call."""
        q = self.status_text[i]
        out = list(q)
        q.clear()
        return out

    def arm(self, i: int, force: bool = False) -> CommandResult:
        if self.armed[i]:
            return CommandResult.ACCEPTED
        if not force:
            why = self.prearm_failure(i)
            if why is not None:
                self._say(i, SEV_CRITICAL, why)
                return CommandResult.DENIED
        self.armed[i] = True
        self.has_flown[i] = False
        self.takeoff_latched[i] = False
        self.ground_t[i] = self.t_s
        self._say(i, SEV_INFO, "Armed by external command")
        return CommandResult.ACCEPTED

    def disarm(self, i: int, force: bool = False, reason: str = "external command") -> CommandResult:
        if not self.armed[i]:
            return CommandResult.ACCEPTED
        if not force and self.landed_state[i] != LandedState.ON_GROUND:
            self._say(i, SEV_CRITICAL, "Disarming denied: not landed")
            return CommandResult.DENIED
        self.armed[i] = False
        self.takeoff_latched[i] = False
        self.landed_state[i] = int(LandedState.ON_GROUND)
        self._say(i, SEV_INFO, f"Disarmed by {reason}")
        return CommandResult.ACCEPTED

    def takeoff(self, i: int, altitude_m: float | None = None) -> CommandResult:
        """AUTO.TAKEOFF to altitude_m above home (None/NaN: MIS_TAKEOFF_ALT). Like PX4, the
        mode switch is accepted while disarmed; the climb starts once armed."""
        try:
            alt = float(self.p["MIS_TAKEOFF_ALT"][i] if altitude_m is None else altitude_m)
        except (TypeError, ValueError):
            return CommandResult.DENIED
        if math.isnan(alt):
            alt = float(self.p["MIS_TAKEOFF_ALT"][i])
        if not math.isfinite(alt):
            self._say(i, SEV_CRITICAL, "Takeoff denied: invalid altitude")
            return CommandResult.DENIED
        if not self.est.initialised:
            return CommandResult.TEMPORARILY_REJECTED
        pos = self.est.pos_m[i]
        if self.mode[i] == FlightMode.TAKEOFF and self.armed[i]:
            # Repeated takeoff while taking off: keep the climb going, only the altitude changes.
            self.takeoff_target[i, 2] = max(alt, pos[2])
            return CommandResult.ACCEPTED
        self.takeoff_target[i] = (pos[0], pos[1], max(alt, pos[2]))
        if alt < pos[2]:
            self._say(i, SEV_WARNING, "Already higher than takeoff altitude")
        self._set_mode(i, FlightMode.TAKEOFF)
        return CommandResult.ACCEPTED

    def land(self, i: int) -> CommandResult:
        if self.est.initialised:
            self.land_xy[i] = self._stop_point(i)[:2]
        self._set_mode(i, FlightMode.LAND)
        return CommandResult.ACCEPTED

    def hold(self, i: int, mode: FlightMode = FlightMode.LOITER) -> CommandResult:
        if not self.est.initialised:
            return CommandResult.TEMPORARILY_REJECTED
        self.hold_pos[i] = self._stop_point(i) if self._in_air(i) else self.est.pos_m[i]
        self._set_mode(i, mode)
        return CommandResult.ACCEPTED

    def offboard_available(self, i: int) -> bool:
        return self.stream.available(i, self.t_s, float(self.p["COM_OF_LOSS_T"][i]))

    def set_mode(self, i: int, mode) -> CommandResult:
        try:
            mode = FlightMode(int(mode))
        except (TypeError, ValueError):
            return CommandResult.UNSUPPORTED
        if mode == FlightMode.TAKEOFF:
            return self.takeoff(i, None)
        if mode == FlightMode.LAND:
            return self.land(i)
        if mode in (FlightMode.LOITER, FlightMode.POSCTL):
            return self.hold(i, mode)
        if mode in (FlightMode.MISSION, FlightMode.RTL):
            return CommandResult.UNSUPPORTED if self.auto_modes is None else self.auto_modes(i, mode)
        if mode == FlightMode.MANUAL:
            if self._in_air(i):
                self._say(i, SEV_CRITICAL, "Switching to Manual is currently not available: no manual control")
                return CommandResult.DENIED
            self._set_mode(i, FlightMode.MANUAL)
            return CommandResult.ACCEPTED
        if mode == FlightMode.OFFBOARD:
            if not self.offboard_available(i):
                self._say(i, SEV_CRITICAL, "Switching to Offboard is currently not available")
                return CommandResult.DENIED
            self.hold_pos[i] = self.est.pos_m[i]
            self._set_mode(i, FlightMode.OFFBOARD)
            return CommandResult.ACCEPTED
        return CommandResult.UNSUPPORTED

    # --- per tick (vectorised) ---------------------------------------------------------------
    def start_takeoff(self, want_takeoff: np.ndarray) -> np.ndarray:
        """PX4 takeoff state machine: an armed vehicle on the ground stays at idle until its
        setpoint asks to climb (`want_takeoff`), then it is flying and the land detector says
        so at once (PX4 leaves 'landed' as soon as the thrust rises). Returns who started."""
        start = np.empty(self.n, dtype=bool)
        takeoff_trigger(want_takeoff, self.t_s, self.armed, self.landed_state, self.takeoff_latched, self.takeoff_t,
                        self.has_flown, self._land_cond_since, start)
        return start

    def check_offboard_loss(self, t_s: float) -> None:
        """Offboard loss failsafe (COM_OF_LOSS_T, action COM_OBL_RC_ACT). Cheap: the bank runs it
        every autopilot tick, so the failsafe fires within one tick of the timeout."""
        args = self.loss_check_args(t_s)
        if args[0] and offboard_lost(*args[1:]):
            self.offboard_lost_events()

    def loss_check_args(self, t_s: float) -> tuple:
        """(check due, then `offboard_lost`'s arguments) for time t_s; not due when already done
        this tick (tick() after the bank's call)."""
        self.t_s = t_s
        due = t_s != self._loss_checked_t
        self._loss_checked_t = t_s
        return due, t_s, self.stream.t_last, self.p["COM_OF_LOSS_T"], self.mode, self._lost

    def offboard_lost_events(self) -> None:
        """The failsafe of every vehicle `offboard_lost` found (its output buffer)."""
        for i in np.flatnonzero(self._lost):
            self._offboard_lost(int(i))

    def tick(self, t_s: float, collective: np.ndarray, hover_thrust: np.ndarray, vel_sp_z: np.ndarray) -> None:
        """Failsafe, land detector, takeoff completion and auto-disarm (the array part in one
        kernel, events per vehicle). collective / vel_sp_z (NaN: none) are the position
        controller's last outputs."""
        est, n = self.est, self.n
        self.check_offboard_loss(t_s)
        vel_sp_z = np.where(np.isnan(vel_sp_z), 0.0, vel_sp_z)
        self.ground_contact = np.empty(n, dtype=bool)
        landed_now, done, expire = np.empty(n, dtype=bool), np.empty(n, dtype=bool), np.empty(n, dtype=bool)
        land_detector(t_s, self.armed, self.landed_state, self.mode, self.takeoff_latched, self.takeoff_t,
                      self.has_flown, self.ground_t, self._land_cond_since, collective, hover_thrust,
                      vel_sp_z, est.vel_m_s, est.rates_rad_s, est.pos_m[:, 2], self.takeoff_target[:, 2],
                      self.land_params(), self.ground_contact, landed_now, done, expire)
        self.tick_events(landed_now, done, expire)

    def land_params(self) -> LandDetectorParams:
        """The land detector's parameters, rebuilt only when a parameter changes."""
        if self._cp_version != self.p.version:
            self._cp, self._cp_version = LandDetectorParams.from_table(self.p), self.p.version
        return self._cp

    def tick_events(self, landed_now: np.ndarray, done: np.ndarray, expire: np.ndarray) -> None:
        """The land detector's events, per vehicle: landing detected, takeoff complete, auto-disarm."""
        if landed_now.any():
            for i in np.flatnonzero(landed_now):
                self._say(int(i), SEV_INFO, "Landing detected")
        if done.any():
            for i in np.flatnonzero(done):
                self._takeoff_done(int(i))
        if expire.any():
            for i in np.flatnonzero(expire):
                i = int(i)
                self.disarm(i, force=True, reason="auto disarm on land" if self.has_flown[i] else "auto preflight disarming")

    def _takeoff_done(self, i: int) -> None:
        self.hold_pos[i] = self.takeoff_target[i]
        self._set_mode(i, _LOITER)
        self._say(i, SEV_INFO, "Takeoff complete")

    def _offboard_lost(self, i: int) -> None:
        act = int(self.p["COM_OBL_RC_ACT"][i])
        in_air = self._in_air(i)
        if act in (6, 7):   # terminate / disarm
            self.disarm(i, force=True, reason="offboard loss failsafe")
            self.mode[i] = _LOITER
        elif act == 4 or (act == 3):   # land (RTL is not implemented: land in place)
            self.land_xy[i] = self._stop_point(i)[:2]
            self.mode[i] = _LAND
        else:   # 0-2 need RC (absent): PX4 falls back to Hold; 5 is Hold
            self.hold_pos[i] = self._stop_point(i) if in_air else self.est.pos_m[i]
            self.mode[i] = _LOITER
        self.failsafe[i] = True
        self.failsafe_t[i] = self.t_s
        self.mode_changed[i] = True
        self._say(i, SEV_CRITICAL, "Failsafe: offboard control lost")


@njit(cache=True)
def offboard_lost(t_s, t_last, loss_t, mode, out):
    """Commander.check_offboard_loss's test into out (N,) bool: in OFFBOARD with the newest setpoint
    older than COM_OF_LOSS_T; returns how many (compiled: it runs every autopilot tick)."""
    count = 0
    for i in range(mode.shape[0]):
        out[i] = mode[i] == _OFFBOARD and t_s - t_last[i] > loss_t[i]
        count += out[i]
    return count


@njit(cache=True)
def takeoff_trigger(want, t_s, armed, landed_state, latched, takeoff_t, has_flown, land_cond_since, start):
    """Commander.start_takeoff's state change, in place; start (N,) bool: who started."""
    for i in range(armed.shape[0]):
        go = armed[i] and landed_state[i] == _ON_GROUND and bool(want[i]) and not latched[i]
        start[i] = go
        if go:
            latched[i] = True
            takeoff_t[i] = t_s
            has_flown[i] = True
            landed_state[i] = _IN_AIR
            land_cond_since[i] = np.nan


@njit(cache=True)
def flying_mask(armed, landed_state, out):
    """Commander.flying() into out (N,) bool (compiled: numpy's per-call cost on (N,) masks)."""
    for i in range(armed.shape[0]):
        out[i] = armed[i] and landed_state[i] != _ON_GROUND


@njit(cache=True)
def ramp_mask(takeoff_latched, t_s, takeoff_t, ramp_t, out):
    """Commander.in_takeoff_ramp() into out (N,) bool."""
    for i in range(takeoff_latched.shape[0]):
        out[i] = takeoff_latched[i] and t_s - takeoff_t[i] < ramp_t[i]


@njit(cache=True)
def idle_mask(armed, landed_state, takeoff_latched, out):
    """Commander.idle() into out (N,) bool; compiled so the bank's per-tick inner loop shares it."""
    for i in range(armed.shape[0]):
        out[i] = not armed[i] or (landed_state[i] == _ON_GROUND and not takeoff_latched[i])


@njit(cache=True)
def land_detector(t, armed, landed, mode, latched, takeoff_t, has_flown, ground_t, since, collective, hover,
                  vel_sp_z, vel, rates, pos_z, target_z, cp, ground_contact, landed_now, done, expire):
    """Commander.tick's array part (cp: `LandDetectorParams`): land detector, takeoff
    completion, reported landed state, auto-disarm timers; state updated in place, the event
    masks landed_now / done / expire are acted on in Python."""
    for i in range(armed.shape[0]):
        in_air = armed[i] and landed[i] != _ON_GROUND
        low_thr = collective[i] <= cp.mpc_thr_min[i] + (hover[i] - cp.mpc_thr_min[i]) * 0.3
        still = (abs(vel[i, 2]) < cp.lndmc_z_vel_max[i] and math.hypot(vel[i, 0], vel[i, 1]) < cp.lndmc_xy_vel_max[i]
                 and math.sqrt(rates[i, 0] ** 2 + rates[i, 1] ** 2 + rates[i, 2] ** 2) < cp.lndmc_rot_max_rad_s[i])
        vsz = vel_sp_z[i]
        ground_contact[i] = in_air and vsz < -1.1 * cp.lndmc_z_vel_max[i] and still
        in_ramp = latched[i] and t - takeoff_t[i] < cp.mpc_tko_ramp_t[i]
        cond = in_air and low_thr and still and not (vsz > 0.0) and not in_ramp
        if cond:
            if since[i] != since[i]:
                since[i] = t
        else:
            since[i] = np.nan
        landed_now[i] = cond and t - since[i] >= cp.lndmc_trig_time[i]
        if landed_now[i]:
            landed[i] = _ON_GROUND
            latched[i] = False
            ground_t[i] = t
        if not armed[i]:
            landed[i] = _ON_GROUND
        if not armed[i] or landed[i] != _ON_GROUND:
            ground_t[i] = t
        flying = armed[i] and landed[i] != _ON_GROUND
        done[i] = (flying and mode[i] == _TAKEOFF and abs(pos_z[i] - target_z[i]) < cp.nav_mc_alt_rad[i]
                   and abs(vel[i, 2]) < 0.3)
        m = _LOITER if done[i] else mode[i]
        if flying:
            landed[i] = _LS_TAKEOFF if m == _TAKEOFF else (_LANDING if m == _LAND else _IN_AIR)
        wait = cp.com_disarm_land[i] if has_flown[i] else cp.com_disarm_prflt[i]
        expire[i] = (armed[i] and landed[i] == _ON_GROUND and not latched[i] and wait >= 0
                     and t - ground_t[i] >= wait)
