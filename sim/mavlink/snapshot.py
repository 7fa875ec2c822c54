"""The vehicle state as the telemetry encoders read it: NED/FRD views of one autopilot tick.

The autopilot keeps its estimate in batched ENU/FLU arrays (`bank.est`, `EstimateArrays`). Once
per tick, the first encoder that asks converts every vehicle's rows to NED/FRD in one pass
(`SwarmRows`, shared by all endpoints of a bank through `SwarmSnapshots.of(bank)`); each
endpoint then reads its own row through a `VehicleSnapshot`. Row groups are converted on first
use (pose: position/velocity; att: attitude/rates; imu: specific force/magnetometer), since most
ticks stream only the 50 Hz pose and attitude. Frame changes are protocol.frames' (its axis maps
on plain floats for small swarms, its array functions for large ones: the same floats).
"""
from __future__ import annotations

import math
import weakref
from typing import Protocol

import numpy as np

from protocol import frames
from protocol.constants import STANDARD_GRAVITY_M_S2
from protocol.frames import ENU_NED, FLU_FRD, apply_axes

MAG_NED_GAUSS = (0.216, 0.015, 0.425)     # Earth's field, roughly Zurich's (WMM), north/east/down
ROWS_FLOAT_MAX = 64      # swarms up to this size: rows in plain floats; larger: numpy over (N,) arrays

_MAG_ENU = frames.ned_to_enu(np.array(MAG_NED_GAUSS)).tolist()


class EstimateArrays(Protocol):
    """The autopilot's batched estimate (`AutopilotBank.est`): row i is vehicle i; ENU, FLU body.
    A tick replaces the arrays (new objects), which is how `SwarmSnapshots` sees a new tick."""
    pos_m: np.ndarray           # (N, 3)
    vel_m_s: np.ndarray         # (N, 3)
    acc_m_s2: np.ndarray        # (N, 3) kinematic acceleration (gravity removed)
    quat_wxyz: np.ndarray       # (N, 4) FLU body in ENU
    rates_rad_s: np.ndarray     # (N, 3) FLU


class BatchedBank(Protocol):
    """What the snapshots need of an autopilot bank."""
    est: EstimateArrays


def rotate_world_to_body(w, x, y, z, vx, vy, vz) -> list:
    """World vector -> body axes for attitude q = (w, x, y, z) (body->world, Hamilton): R^T v.
    Plain floats or (N,) arrays (elementwise, the same operations in the same order)."""
    return [(1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + w * z) * vy + 2 * (x * z - w * y) * vz,
            2 * (x * y - w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + w * x) * vz,
            2 * (x * z + w * y) * vx + 2 * (y * z - w * x) * vy + (1 - 2 * (x * x + y * y)) * vz]


def euler_from_quat(q_wxyz) -> tuple[float, float, float]:
    """(roll, pitch, yaw) ZYX Tait-Bryan angles of q, radians."""
    w, x, y, z = (float(c) for c in q_wxyz)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _apply_rows(amap: tuple, rows: list) -> list:
    """`apply_axes(amap, r)` for every row (the same negations), in one comprehension."""
    (a, sa), (b, sb), (c, sc) = amap
    return [[r[a] if sa > 0 else -r[a], r[b] if sb > 0 else -r[b], r[c] if sc > 0 else -r[c]] for r in rows]


class SwarmRows:
    """NED/FRD rows of every vehicle of one bank for one tick (lists of per-vehicle lists).
    The accelerometer's specific force is the kinematic acceleration with PX4's standard
    gravity added back (the constant the companion uses to undo it)."""
    __slots__ = ("t_s", "pos_ref", "q_ref", "_est", "_pose", "_att", "_imu", "_q_rows")

    def __init__(self, est: EstimateArrays, t_s: float):
        self.t_s, self.pos_ref, self.q_ref = t_s, est.pos_m, est.quat_wxyz
        self._est = est
        self._pose = self._att = self._imu = self._q_rows = None

    def _q(self) -> np.ndarray:
        return np.asarray(self._est.quat_wxyz, dtype=float)

    def pose(self) -> tuple:
        """(pos_enu, pos_ned, vel_ned) rows."""
        if self._pose is None:
            est = self._est
            pos = np.asarray(est.pos_m, dtype=float)
            if len(pos) <= ROWS_FLOAT_MAX:
                pos_enu = pos.tolist()
                self._pose = (pos_enu, _apply_rows(ENU_NED, pos_enu),
                              _apply_rows(ENU_NED, np.asarray(est.vel_m_s, dtype=float).tolist()))
            else:
                self._pose = (pos.tolist(), frames.enu_to_ned(pos).tolist(),
                              frames.enu_to_ned(np.asarray(est.vel_m_s, dtype=float)).tolist())
        return self._pose

    def att(self) -> tuple:
        """(q_ned, rates_frd) rows."""
        if self._att is None:
            q = self._q()
            rates = np.asarray(self._est.rates_rad_s, dtype=float)
            if len(q) <= ROWS_FLOAT_MAX:
                conv = frames.quat_enu_flu_to_ned_frd_floats
                self._att = ([conv(w, x, y, z) for w, x, y, z in self._quat_rows(q)],
                             _apply_rows(FLU_FRD, rates.tolist()))
            else:
                self._att = (frames.quat_enu_flu_to_ned_frd(q).tolist(), frames.flu_to_frd(rates).tolist())
        return self._att

    def _quat_rows(self, q: np.ndarray) -> list:
        if self._q_rows is None:
            self._q_rows = q.tolist()
        return self._q_rows

    def imu(self) -> tuple:
        """(acc_frd, mag_frd) rows: specific force and magnetic field in the FRD body."""
        if self._imu is None:
            q = self._q()
            acc_a = np.asarray(self._est.acc_m_s2, dtype=float)
            g = STANDARD_GRAVITY_M_S2
            if len(q) <= ROWS_FLOAT_MAX:
                mx, my, mz = _MAG_ENU
                acc_frd, mag_frd = [], []
                for (w, x, y, z), (ax, ay, az) in zip(self._quat_rows(q), acc_a.tolist()):
                    acc_frd.append(apply_axes(FLU_FRD, rotate_world_to_body(w, x, y, z, ax, ay, az + g)))
                    mag_frd.append(apply_axes(FLU_FRD, rotate_world_to_body(w, x, y, z, mx, my, mz)))
                self._imu = (acc_frd, mag_frd)
            else:
                w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
                f = (acc_a[:, 0], acc_a[:, 1], acc_a[:, 2] + g)
                mag = [np.full(len(q), c) for c in _MAG_ENU]
                self._imu = (frames.flu_to_frd(np.stack(rotate_world_to_body(w, x, y, z, *f), axis=-1)).tolist(),
                             frames.flu_to_frd(np.stack(rotate_world_to_body(w, x, y, z, *mag), axis=-1)).tolist())
        return self._imu


class SwarmSnapshots:
    """The rows of one bank's current tick, shared by the telemetry of all its vehicles."""
    __slots__ = ("bank", "rows", "__weakref__")

    def __init__(self, bank: BatchedBank):
        self.bank = bank
        self.rows: SwarmRows | None = None

    def rows_at(self, t_s: float) -> SwarmRows:
        """The rows at `t_s` (new ones on the first request of a tick, or for new arrays)."""
        est, rows = self.bank.est, self.rows
        if rows is None or rows.t_s != t_s or rows.pos_ref is not est.pos_m or rows.q_ref is not est.quat_wxyz:
            rows = self.rows = SwarmRows(est, t_s)
        return rows

    @staticmethod
    def of(bank: BatchedBank) -> "SwarmSnapshots":
        """The one instance for `bank` (kept while the bank lives)."""
        cache = _SHARED.get(bank)
        if cache is None:
            cache = _SHARED[bank] = SwarmSnapshots(bank)
        return cache


_SHARED: "weakref.WeakKeyDictionary[object, SwarmSnapshots]" = weakref.WeakKeyDictionary()


class VehicleSnapshot:
    """Vehicle i's NED/FRD state at tick `t_s` (plain floats: cheap to pack). Attributes:
    pos_ned, vel_ned, q_ned (FRD body in NED, w >= 0), rates_frd, acc_frd (specific force),
    mag_frd (gauss), pos_enu; `euler` (roll, pitch, yaw in NED) and `geo` (lat, lon, alt AMSL;
    NaN for a non-finite position) are computed on first use (only a few streams need them)."""
    __slots__ = ("t_s", "_rows", "_i", "_home_geo", "_euler", "_geo")

    def __init__(self, rows: SwarmRows, i: int, home_geo: tuple[float, float, float]):
        self.t_s, self._rows, self._i, self._home_geo = rows.t_s, rows, i, home_geo
        self._euler = self._geo = None

    pos_ned = property(lambda s: s._rows.pose()[1][s._i])
    vel_ned = property(lambda s: s._rows.pose()[2][s._i])
    pos_enu = property(lambda s: s._rows.pose()[0][s._i])
    q_ned = property(lambda s: s._rows.att()[0][s._i])
    rates_frd = property(lambda s: s._rows.att()[1][s._i])
    acc_frd = property(lambda s: s._rows.imu()[0][s._i])
    mag_frd = property(lambda s: s._rows.imu()[1][s._i])

    @property
    def euler(self) -> tuple[float, float, float]:
        if self._euler is None:
            self._euler = euler_from_quat(self.q_ned)
        return self._euler

    @property
    def geo(self) -> tuple[float, float, float]:
        if self._geo is None:
            e, n, u = self.pos_enu
            self._geo = (frames.enu_to_geodetic((e, n, u), *self._home_geo) if math.isfinite(e + n + u)
                         else (math.nan, math.nan, math.nan))
        return self._geo

    def __repr__(self) -> str:
        return f"VehicleSnapshot(t_s={self.t_s}, pos_ned={self.pos_ned}, q_ned={self.q_ned})"
