"""Manual control for N vehicles: MANUAL_CONTROL (PX4's MAVLink joystick input) and the
POSCTL / ALTCTL flight tasks that need it.

As PX4 (1.14): POSCTL and ALTCTL require manual control input; without it (no MANUAL_CONTROL
for COM_RC_LOSS_T, or COM_RC_IN_MODE 0 "RC only" / 4 "disabled", there being no RC here) the
mode switch is TEMPORARILY_REJECTED with "... No manual control input". Losing the input while
in one of them is the RC-loss failsafe, NAV_RCL_ACT: 1 Hold, 2 Return (not flown here: Land
in place, as the offboard-loss failsafe), 3 Land, 5 / 6 disarm; 0 keeps the mode.

Sticks (MANUAL_CONTROL x pitch, y roll, r yaw in [-1000, 1000], z throttle [0, 1000], 500 the
centre): deadzone MPC_HOLD_DZ; z -> climb rate up to MPC_Z_VEL_MAX_UP / _DN, altitude held
when centred; r -> yaw rate MPC_MAN_Y_MAX. POSCTL: x / y -> horizontal velocity in heading
axes up to MPC_VEL_MANUAL, the position held (where the vehicle stops) when centred. ALTCTL:
x / y -> tilt up to MPC_MAN_TILT_MAX (as an acceleration g tan(tilt)); centred sticks level
the vehicle and nothing holds the horizontal position (it drifts, as PX4's altitude mode).
"""
from __future__ import annotations

import math

import numpy as np

from sim.autopilot.api import CommandResult, FlightMode
from sim.autopilot.commander import SEV_CRITICAL, Commander
from sim.autopilot.hover_thrust_estimator import G_M_S2
from sim.autopilot.params import ParamTable

_POSCTL, _ALTCTL = int(FlightMode.POSCTL), int(FlightMode.ALTCTL)
_MODE_NAMES = {FlightMode.POSCTL: "Position", FlightMode.ALTCTL: "Altitude"}


class ManualControl:
    """Latest sticks per vehicle (`sticks` (N, 4): x, y, z centred at 0, r; all in [-1, 1]) and
    when they came (`t_last`)."""

    def __init__(self, n: int, dt_s: float, params: ParamTable, com: Commander):
        self.n, self.dt_s, self.p, self.com = n, dt_s, params, com
        self.sticks = np.zeros((n, 4))
        self.t_last = np.full(n, -np.inf)
        self.lost = np.zeros(n, dtype=bool)

    def record(self, i: int, x: float, y: float, z: float, r: float, t_s: float) -> CommandResult:
        """MANUAL_CONTROL's axes (x, y, r in [-1000, 1000], z in [0, 1000]); DENIED if a value is
        out of range or the joystick is not an accepted input (COM_RC_IN_MODE)."""
        if int(self.p["COM_RC_IN_MODE"][i]) in (0, 4):
            return CommandResult.DENIED
        vals = (x, y, z, r)
        if not all(math.isfinite(v) for v in vals) or not (all(abs(v) <= 1000 for v in (x, y, r)) and 0 <= z <= 1000):
            return CommandResult.DENIED
        self.sticks[i] = (x / 1000.0, y / 1000.0, (z - 500.0) / 500.0, r / 1000.0)
        self.t_last[i] = t_s
        self.lost[i] = False
        return CommandResult.ACCEPTED

    def available(self, i: int) -> bool:
        return bool(self.com.t_s - self.t_last[i] <= self.p["COM_RC_LOSS_T"][i])

    def set_mode(self, i: int, mode: FlightMode) -> CommandResult:
        """POSCTL / ALTCTL: refused without manual control input, else Hold-like entry (the
        braking point) in that mode."""
        if not self.available(i):
            self.com._say(i, SEV_CRITICAL, f"Switching to {_MODE_NAMES[mode]} is currently not possible: "
                                           "No manual control input")
            return CommandResult.TEMPORARILY_REJECTED
        return self.com.hold(i, mode)

    def check_loss(self) -> None:
        """The RC-loss failsafe (NAV_RCL_ACT) for vehicles in POSCTL / ALTCTL."""
        com = self.com
        manual = (com.mode == _POSCTL) | (com.mode == _ALTCTL)
        if not manual.any():
            return
        late = manual & (com.t_s - self.t_last > self.p["COM_RC_LOSS_T"]) & ~self.lost
        for i in np.flatnonzero(late):
            i = int(i)
            self.lost[i] = True
            act = int(self.p["NAV_RCL_ACT"][i])
            if act == 0:
                continue
            com._say(i, SEV_CRITICAL, "Failsafe: manual control lost")
            if act in (5, 6):
                com.disarm(i, force=True, reason="manual control loss failsafe")
            elif act in (2, 3):
                com.land(i)
            else:
                com.hold(i)
            com.failsafe[i] = True
            com.failsafe_t[i] = com.t_s

    def update(self, tasks, pos: np.ndarray, yaw: np.ndarray) -> None:
        """Rewrite `tasks`' setpoints of the vehicles in POSCTL / ALTCTL from their sticks."""
        com = self.com
        self.check_loss()
        manual = (com.mode == _POSCTL) | (com.mode == _ALTCTL)
        if not manual.any():
            return
        p, dt = self.p, self.dt_s
        for i in np.flatnonzero(manual):
            i = int(i)
            x, y, z, r = (0.0, 0.0, 0.0, 0.0) if self.lost[i] else self.sticks[i]
            dz = float(p["MPC_HOLD_DZ"][i])
            x, y, z, r = (0.0 if abs(s) <= dz else s for s in (x, y, z, r))
            c, s = math.cos(yaw[i]), math.sin(yaw[i])
            fwd_e, fwd_n, right_e, right_n = c, s, s, -c
            if com.mode[i] == _ALTCTL:                 # the flight-task kernel sets nothing here
                tasks.pos_sp[i, 2], tasks.vel_sp[i, 2], tasks.acc_sp[i, 2] = com.hold_pos[i, 2], 0.0, np.nan
            if z != 0.0:
                tasks.pos_sp[i, 2] = np.nan
                tasks.vel_sp[i, 2] = z * float(p["MPC_Z_VEL_MAX_UP"][i] if z > 0 else p["MPC_Z_VEL_MAX_DN"][i])
                com.hold_pos[i, 2] = pos[i, 2]
            if com.mode[i] == _ALTCTL:
                a = G_M_S2 * math.tan(math.radians(float(p["MPC_MAN_TILT_MAX"][i])))
                tasks.pos_sp[i, :2] = np.nan
                tasks.vel_sp[i, :2] = np.nan
                tasks.acc_sp[i, :2] = (a * (x * fwd_e + y * right_e), a * (x * fwd_n + y * right_n))
            elif x != 0.0 or y != 0.0:
                v = float(p["MPC_VEL_MANUAL"][i])
                tasks.pos_sp[i, :2] = np.nan
                tasks.vel_sp[i, :2] = (v * (x * fwd_e + y * right_e), v * (x * fwd_n + y * right_n))
                com.hold_pos[i, :2] = com._stop_point(i)[:2]
            if r != 0.0:
                rate = -r * math.radians(float(p["MPC_MAN_Y_MAX"][i]))   # stick right: clockwise
                tasks.yaw_sp[i] = math.remainder(tasks.yaw_sp[i] + rate * dt, 2 * math.pi)
                tasks.yaw_rate_ff[i] = rate
