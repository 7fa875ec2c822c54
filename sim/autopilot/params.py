"""PX4-named autopilot parameters with PX4 defaults and ranges, one value per vehicle.

`ParamTable` keeps every parameter as an (N,) float array so the vectorised controllers read
`table["MPC_XY_P"]` for all vehicles at once; `ParamStore` is the per-vehicle view the MAVLink
endpoint uses for PARAM_* messages (`get`, `set`, `names`, `info`). `set` returns False and keeps
the old value when the name is unknown, the value is not finite or it is outside [min, max]
(PX4 rejects out-of-range values the same way). Angles keep PX4's units (degrees).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float
    min: float
    max: float
    is_int: bool = False       # MAV_PARAM_TYPE_INT32 on the wire when True, else REAL32
    unit: str = ""
    description: str = ""


def _f(name, default, lo, hi, unit="", desc=""):
    return ParamDef(name, float(default), float(lo), float(hi), False, unit, desc)


def _i(name, default, lo, hi, unit="", desc=""):
    return ParamDef(name, float(default), float(lo), float(hi), True, unit, desc)


PARAM_DEFS: tuple[ParamDef, ...] = (
    # Multicopter position control (mc_pos_control)
    _f("MPC_XY_P", 0.95, 0.0, 2.0, "1/s", "horizontal position P gain"),
    _f("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "1/s", "horizontal velocity P gain (to acceleration)"),
    _f("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "1/s^2", "horizontal velocity I gain"),
    _f("MPC_XY_VEL_D_ACC", 0.2, 0.1, 2.0, "", "horizontal velocity D gain"),
    _f("MPC_Z_P", 1.0, 0.1, 1.5, "1/s", "vertical position P gain"),
    _f("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "1/s", "vertical velocity P gain"),
    _f("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0, "1/s^2", "vertical velocity I gain"),
    _f("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "", "vertical velocity D gain"),
    _f("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg", "maximum tilt in the air"),
    _f("MPC_TILTMAX_LND", 12.0, 10.0, 89.0, "deg", "maximum tilt during landing"),
    _f("MPC_THR_MIN", 0.12, 0.05, 0.5, "norm", "minimum collective thrust in the air"),
    _f("MPC_THR_MAX", 1.0, 0.0, 1.0, "norm", "maximum collective thrust"),
    _f("MPC_THR_HOVER", 0.5, 0.1, 0.8, "norm", "hover thrust (used when MPC_USE_HTE=0, and as HTE prior)"),
    _i("MPC_USE_HTE", 1, 0, 1, "", "use the hover thrust estimate instead of MPC_THR_HOVER"),
    _f("MPC_THR_XY_MARG", 0.3, 0.0, 0.5, "norm", "horizontal thrust margin kept when prioritising vertical"),
    _f("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s", "maximum horizontal velocity"),
    _f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", "maximum ascent velocity"),
    _f("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", "maximum descent velocity"),
    _f("MPC_ACC_HOR_MAX", 5.0, 2.0, 15.0, "m/s^2", "maximum horizontal acceleration (auto-mode braking)"),
    _f("MPC_LAND_SPEED", 0.7, 0.6, 4.0, "m/s", "landing descent speed (below MPC_LAND_ALT2)"),
    _f("MPC_LAND_ALT1", 10.0, 0.0, 122.0, "m", "altitude for the start of the landing slow-down"),
    _f("MPC_LAND_ALT2", 5.0, 0.0, 122.0, "m", "altitude below which MPC_LAND_SPEED is used"),
    _f("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "m/s", "takeoff climb rate"),
    _f("MPC_TKO_RAMP_T", 3.0, 0.0, 10.0, "s", "smooth takeoff: climb-rate limit ramps up over this time"),
    _f("MPC_VELD_LP", 5.0, 0.0, 10.0, "Hz", "low-pass cutoff of the velocity derivative (D term)"),
    _f("MPC_YAWRAUTO_MAX", 45.0, 0.0, 360.0, "deg/s", "maximum yaw rate in auto modes"),
    # Auto-mode trajectories and the orbit flight task (flight_mode_manager)
    _f("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "m/s", "horizontal cruise speed in auto modes (mission, RTL, reposition, orbit approach)"),
    _f("MPC_ACC_HOR", 3.0, 2.0, 15.0, "m/s^2", "horizontal acceleration of auto-mode trajectories"),
    _f("MPC_Z_V_AUTO_UP", 3.0, 0.5, 8.0, "m/s", "ascent speed in auto modes"),
    _f("MPC_Z_V_AUTO_DN", 1.5, 0.5, 4.0, "m/s", "descent speed in auto modes"),
    _f("MC_ORBIT_RAD_MAX", 1000.0, 1.0, 10000.0, "m", "maximum orbit radius"),
    # Manual control (MANUAL_CONTROL joystick) and the POSCTL / ALTCTL flight tasks
    _i("COM_RC_IN_MODE", 3, 0, 4, "", "manual control source: 0 RC only, 1 MAVLink only, 2 both (RC first), 3 both "
                                      "(first one kept), 4 none (here there is no RC: 0 and 4 mean no manual control)"),
    _f("COM_RC_LOSS_T", 0.5, 0.0, 35.0, "s", "manual control loss timeout"),
    _i("NAV_RCL_ACT", 2, 0, 6, "", "manual control loss action in POSCTL/ALTCTL: 0 none, 1 hold, 2 return (here: "
                                   "land), 3 land, 5 terminate, 6 lockdown (5, 6: disarm)"),
    _f("MPC_HOLD_DZ", 0.1, 0.0, 1.0, "norm", "stick deadzone"),
    _f("MPC_VEL_MANUAL", 10.0, 3.0, 20.0, "m/s", "horizontal speed at full stick in POSCTL"),
    _f("MPC_MAN_TILT_MAX", 35.0, 0.0, 90.0, "deg", "tilt at full stick in ALTCTL"),
    _f("MPC_MAN_Y_MAX", 150.0, 0.0, 400.0, "deg/s", "yaw rate at full stick"),
    # Multicopter attitude / rate control (mc_att_control, mc_rate_control)
    _f("MC_ROLL_P", 6.5, 0.0, 12.0, "1/s", "roll attitude P gain"),
    _f("MC_PITCH_P", 6.5, 0.0, 12.0, "1/s", "pitch attitude P gain"),
    _f("MC_YAW_P", 2.8, 0.0, 5.0, "1/s", "yaw attitude P gain"),
    _f("MC_YAW_WEIGHT", 0.4, 0.0, 1.0, "", "yaw weight in the attitude error (tilt has priority)"),
    _f("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, "deg/s", "maximum roll rate"),
    _f("MC_PITCHRATE_MAX", 220.0, 0.0, 1800.0, "deg/s", "maximum pitch rate"),
    _f("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "deg/s", "maximum yaw rate"),
    _f("MC_ROLLRATE_P", 0.15, 0.01, 0.5, "", "roll rate P gain"),
    _f("MC_ROLLRATE_I", 0.2, 0.0, 1.0, "", "roll rate I gain"),
    _f("MC_ROLLRATE_D", 0.003, 0.0, 0.01, "", "roll rate D gain"),
    _f("MC_RR_INT_LIM", 0.3, 0.0, 1.0, "", "roll rate integrator limit"),
    _f("MC_PITCHRATE_P", 0.15, 0.01, 0.6, "", "pitch rate P gain"),
    _f("MC_PITCHRATE_I", 0.2, 0.0, 1.0, "", "pitch rate I gain"),
    _f("MC_PITCHRATE_D", 0.003, 0.0, 0.01, "", "pitch rate D gain"),
    _f("MC_PR_INT_LIM", 0.3, 0.0, 1.0, "", "pitch rate integrator limit"),
    _f("MC_YAWRATE_P", 0.2, 0.0, 0.6, "", "yaw rate P gain"),
    _f("MC_YAWRATE_I", 0.1, 0.0, 1.0, "", "yaw rate I gain"),
    _f("MC_YR_INT_LIM", 0.3, 0.0, 1.0, "", "yaw rate integrator limit"),
    # Hover thrust estimator (mc_hover_thrust_estimator)
    _f("HTE_HT_NOISE", 0.0036, 0.0001, 1.0, "norm/sqrt(s)", "hover thrust process noise"),
    _f("HTE_ACC_GATE", 3.0, 1.0, 10.0, "SD", "innovation gate of the acceleration measurement"),
    _f("HTE_HT_ERR_INIT", 0.1, 0.0, 1.0, "norm", "1-sigma initial hover thrust uncertainty"),
    _f("HTE_VXY_THR", 10.0, 0.0, 20.0, "m/s", "no HTE fusion above this horizontal speed"),
    _f("HTE_VZ_THR", 2.0, 0.0, 10.0, "m/s", "no HTE fusion above this vertical speed"),
    # Estimator (EKF2): its output period sets the rate of everything that runs on it
    _i("EKF2_PREDICT_US", 10000, 1000, 20000, "us", "EKF2 filter update period: position estimate, position "
                                                    "control, flight tasks, commander, HTE (read at start)"),
    # Commander
    _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "offboard setpoint loss timeout"),
    _i("COM_OBL_RC_ACT", 0, 0, 7, "", "offboard loss action: 0 position(hold without RC), 1 altitude, 2 manual, "
                                      "3 RTL, 4 land, 5 hold, 6 terminate, 7 disarm"),
    _f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "auto-disarm this long after landing (-1: off)"),
    _f("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "s", "auto-disarm if no takeoff within this time (-1: off)"),
    # Land detector
    _f("LNDMC_Z_VEL_MAX", 0.5, 0.0, 10.0, "m/s", "maximum vertical speed when landed"),
    _f("LNDMC_XY_VEL_MAX", 1.5, 0.0, 10.0, "m/s", "maximum horizontal speed when landed"),
    _f("LNDMC_ROT_MAX", 20.0, 0.0, 180.0, "deg/s", "maximum rotation rate when landed"),
    _f("LNDMC_TRIG_TIME", 1.0, 0.1, 10.0, "s", "time the landed conditions must hold"),
    # Navigator
    _f("MIS_TAKEOFF_ALT", 2.5, 0.0, 1000.0, "m", "takeoff altitude relative to home"),
    _f("NAV_ACC_RAD", 10.0, 0.05, 200.0, "m", "horizontal acceptance radius"),
    _f("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "m", "altitude acceptance radius (takeoff complete)"),
    # Return mode (navigator RTL)
    _f("RTL_RETURN_ALT", 60.0, 0.0, 150.0, "m", "return altitude above home (climb to it if lower)"),
    _f("RTL_DESCEND_ALT", 30.0, 2.0, 100.0, "m", "descend to this altitude above home before the land delay"),
    _f("RTL_LAND_DELAY", 0.0, -1.0, 300.0, "s", "loiter this long at RTL_DESCEND_ALT before landing (-1: for ever)"),
    # Geofence (navigator)
    _i("GF_ACTION", 2, 0, 5, "", "geofence breach action: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land"),
    _f("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, "m", "maximum horizontal distance from home (0: off)"),
    _f("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, "m", "maximum altitude above home (0: off)"),
    _i("GF_PREDICT", 1, 0, 1, "", "check the braking point (MPC_ACC_HOR) instead of the position"),
    # System
    _i("MAV_SYS_ID", 1, 1, 250, "", "MAVLink system id (set per vehicle to robot number)"),
    _i("MAV_COMP_ID", 1, 1, 250, "", "MAVLink component id"),
    _i("SYS_FAILURE_EN", 0, 0, 1, "", "enable failure injection (MAV_CMD_INJECT_FAILURE; 0: DENIED)"),
    # Payload deliverer (gripper): the cable hook
    _f("PD_GRIPPER_TO", 3.0, 0.0, 60.0, "s", "gripper actuation time: ACCEPTED this long after IN_PROGRESS"),
)

PARAM_INDEX: dict[str, int] = {d.name: k for k, d in enumerate(PARAM_DEFS)}
_DEF = {d.name: d for d in PARAM_DEFS}


class ParamTable:
    """All parameters of all N vehicles: `table[name]` is the live (N,) float array."""

    def __init__(self, n: int):
        self.n = n
        self._values: dict[str, np.ndarray] = {d.name: np.full(n, d.default) for d in PARAM_DEFS}
        self.version = 0          # bumps on every accepted change (lets controllers cache)
        self._stacks: dict[tuple, tuple[int, np.ndarray]] = {}

    def stack(self, *names: str) -> np.ndarray:
        """(N, len(names)) array of the named parameters, cached until a parameter changes.
        Read-only for callers (controllers use it for per-axis gain vectors)."""
        hit = self._stacks.get(names)
        if hit is not None and hit[0] == self.version:
            return hit[1]
        arr = np.stack([self._values[nm] for nm in names], axis=1)
        self._stacks[names] = (self.version, arr)
        return arr

    def __getitem__(self, name: str) -> np.ndarray:
        return self._values[name]

    def get(self, i: int, name: str) -> float:
        d = _DEF.get(name)
        if d is None:
            raise KeyError(f"unknown parameter {name!r}")
        v = float(self._values[name][i])
        return float(int(v)) if d.is_int else v

    def set(self, i: int, name: str, value) -> bool:
        d = _DEF.get(name)
        if d is None:
            return False
        try:
            v = float(value)
        except (TypeError, ValueError):
            return False
        if not math.isfinite(v) or v < d.min or v > d.max:
            return False
        if d.is_int:
            if v != round(v):
                return False
            v = float(round(v))
        self._values[name][i] = v
        self.version += 1
        return True

    def store(self, i: int) -> "ParamStore":
        return ParamStore(self, i)


class ParamStore:
    """Per-vehicle view of a ParamTable (what `bank.params[i]` returns)."""

    def __init__(self, table: ParamTable, index: int):
        self._table = table
        self.index = index

    def get(self, name: str) -> float:
        """Current value; raises KeyError on an unknown name."""
        return self._table.get(self.index, name)

    def set(self, name: str, value) -> bool:
        """True if accepted; False (old value kept) if unknown, not finite, out of range, or a
        non-integer for an integer parameter."""
        return self._table.set(self.index, name, value)

    def names(self) -> list[str]:
        """All parameter names in their fixed index order (PARAM_VALUE.param_index)."""
        return [d.name for d in PARAM_DEFS]

    def info(self, name: str) -> ParamDef:
        return _DEF[name]

    def index_of(self, name: str) -> int:
        return PARAM_INDEX[name]

    def __contains__(self, name: str) -> bool:
        return name in _DEF

    def __len__(self) -> int:
        return len(PARAM_DEFS)

    def __iter__(self) -> Iterator[tuple[str, float]]:
        for d in PARAM_DEFS:
            yield d.name, self.get(d.name)
