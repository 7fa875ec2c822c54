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
from protocol.frames import ENU_NED, FLU_FRD
from protocol.jit_cache import refresh_if_stale
from sim.autopilot import jit
from sim.autopilot.jit import njit, qmul
from sim.mavlink.telemetry_kernels import euler_ned as _euler_ned

refresh_if_stale(__file__, jit.__file__)       # qmul compiled in

MAG_NED_GAUSS = (0.216, 0.015, 0.425)     # Earth's field, roughly Zurich's (WMM), north/east/down

_MAG_ENU = np.ascontiguousarray(frames.ned_to_enu(np.array(MAG_NED_GAUSS)), dtype=float)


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


@njit(cache=True)
def _rotate_inv(w, x, y, z, vx, vy, vz):
    """World vector -> body axes for attitude q = (w, x, y, z) (body->world, Hamilton): R^T v."""
    return ((1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + w * z) * vy + 2 * (x * z - w * y) * vz,
            2 * (x * y - w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + w * x) * vz,
            2 * (x * z + w * y) * vx + 2 * (y * z - w * x) * vy + (1 - 2 * (x * x + y * y)) * vz)


@njit(cache=True)
def _axes(src, k, idx, sign, dst):
    """dst[k] = src[k] converted by the signed axis map (idx, sign) (protocol.frames.axis_map)."""
    for j in range(3):
        v = src[k, idx[j]]
        dst[k, j] = v if sign[j] > 0 else -v


@njit(cache=True)
def _pose_rows(pos, vel, idx, sign, pos_ned, vel_ned):
    for k in range(pos.shape[0]):
        _axes(pos, k, idx, sign, pos_ned)
        _axes(vel, k, idx, sign, vel_ned)


@njit(cache=True)
def _att_rows(q, rates, left, right, idx, sign, q_ned, rates_frd):
    """q_ned = left * q * right on the w >= 0 hemisphere (protocol.frames' quaternion
    conversion, same products in the same order); rates by the body axis map."""
    for k in range(q.shape[0]):
        w, x, y, z = qmul(left[0], left[1], left[2], left[3], q[k, 0], q[k, 1], q[k, 2], q[k, 3])
        w, x, y, z = qmul(w, x, y, z, right[0], right[1], right[2], right[3])
        if not w >= 0:
            w, x, y, z = -w, -x, -y, -z
        q_ned[k, 0], q_ned[k, 1], q_ned[k, 2], q_ned[k, 3] = w, x, y, z
        _axes(rates, k, idx, sign, rates_frd)


@njit(cache=True)
def _imu_rows(q, acc, g, mag, idx, sign, acc_frd, mag_frd):
    """Specific force (acc + g up) and the magnetic field in the FRD body."""
    for k in range(q.shape[0]):
        w, x, y, z = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        f = _rotate_inv(w, x, y, z, acc[k, 0], acc[k, 1], acc[k, 2] + g)
        m = _rotate_inv(w, x, y, z, mag[0], mag[1], mag[2])
        for j in range(3):
            a, b = f[idx[j]], m[idx[j]]
            acc_frd[k, j] = a if sign[j] > 0 else -a
            mag_frd[k, j] = b if sign[j] > 0 else -b


def _axis_arrays(amap: tuple) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([j for j, _ in amap], dtype=np.int64), np.array([sg for _, sg in amap], dtype=float))


_ENU_NED_IDX, _ENU_NED_SIGN = _axis_arrays(ENU_NED)
_FLU_FRD_IDX, _FLU_FRD_SIGN = _axis_arrays(FLU_FRD)
_Q_LEFT, _Q_RIGHT = (np.ascontiguousarray(frames.quat_enu_flu_to_ned_frd_factors()[k], dtype=float) for k in (0, 1))


def euler_from_quat(q_wxyz) -> tuple[float, float, float]:
    """(roll, pitch, yaw) ZYX Tait-Bryan angles of q, radians."""
    w, x, y, z = (float(c) for c in q_wxyz)
    return _euler_ned(w, x, y, z)


class SwarmRows:
    """NED/FRD rows of every vehicle of one bank for one tick, each group computed on first use
    by one compiled pass over the estimate arrays: as arrays (`*_arrays`, the batched telemetry
    kernel's input) and as lists of per-vehicle lists (the Python encoders'). The
    accelerometer's specific force is the kinematic acceleration with PX4's standard gravity
    added back (the constant the companion uses to undo it)."""
    __slots__ = ("t_s", "pos_ref", "q_ref", "_est", "_pose", "_att", "_imu", "_pose_a", "_att_a", "_imu_a")

    def __init__(self, est: EstimateArrays, t_s: float):
        self.t_s, self.pos_ref, self.q_ref = t_s, est.pos_m, est.quat_wxyz
        self._est = est
        self._pose = self._att = self._imu = None
        self._pose_a = self._att_a = self._imu_a = None

    def pose_arrays(self) -> tuple:
        """(pos_enu, pos_ned, vel_ned) arrays (N, 3)."""
        if self._pose_a is None:
            pos = np.ascontiguousarray(self._est.pos_m, dtype=float)
            pos_ned, vel_ned = np.empty_like(pos), np.empty_like(pos)
            _pose_rows(pos, np.ascontiguousarray(self._est.vel_m_s, dtype=float), _ENU_NED_IDX, _ENU_NED_SIGN,
                       pos_ned, vel_ned)
            self._pose_a = (pos, pos_ned, vel_ned)
        return self._pose_a

    def att_arrays(self) -> tuple:
        """(q_ned, rates_frd) arrays (N, 4), (N, 3)."""
        if self._att_a is None:
            q = np.ascontiguousarray(self._est.quat_wxyz, dtype=float)
            rates = np.ascontiguousarray(self._est.rates_rad_s, dtype=float)
            q_ned, rates_frd = np.empty_like(q), np.empty_like(rates)
            _att_rows(q, rates, _Q_LEFT, _Q_RIGHT, _FLU_FRD_IDX, _FLU_FRD_SIGN, q_ned, rates_frd)
            self._att_a = (q_ned, rates_frd)
        return self._att_a

    def imu_arrays(self) -> tuple:
        """(acc_frd, mag_frd) arrays (N, 3): specific force and magnetic field in the FRD body."""
        if self._imu_a is None:
            q = np.ascontiguousarray(self._est.quat_wxyz, dtype=float)
            acc = np.ascontiguousarray(self._est.acc_m_s2, dtype=float)
            acc_frd, mag_frd = np.empty_like(acc), np.empty_like(acc)
            _imu_rows(q, acc, STANDARD_GRAVITY_M_S2, _MAG_ENU, _FLU_FRD_IDX, _FLU_FRD_SIGN, acc_frd, mag_frd)
            self._imu_a = (acc_frd, mag_frd)
        return self._imu_a

    def pose(self) -> tuple:
        """(pos_enu, pos_ned, vel_ned) rows."""
        if self._pose is None:
            self._pose = tuple(a.tolist() for a in self.pose_arrays())
        return self._pose

    def att(self) -> tuple:
        """(q_ned, rates_frd) rows."""
        if self._att is None:
            self._att = tuple(a.tolist() for a in self.att_arrays())
        return self._att

    def imu(self) -> tuple:
        """(acc_frd, mag_frd) rows: specific force and magnetic field in the FRD body."""
        if self._imu is None:
            self._imu = tuple(a.tolist() for a in self.imu_arrays())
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
            self._geo = (frames.enu_to_geodetic_scalars(e, n, u, *self._home_geo) if math.isfinite(e + n + u)
                         else (math.nan, math.nan, math.nan))
        return self._geo

    def __repr__(self) -> str:
        return f"VehicleSnapshot(t_s={self.t_s}, pos_ned={self.pos_ned}, q_ned={self.q_ned})"
