"""Per-tick NED/FRD snapshots of a vehicle's estimate for the telemetry encoders: one vehicle's
(`_Snapshot`, from `bank.estimate(i)`), or every vehicle's rows of one bank at once (`_SwarmRows`,
from its batched estimate arrays, shared by the endpoints through `_SwarmCache`; `_RowSnapshot`
is one vehicle's view of them). Both give the same floats (tests/test_links_sim.py).
"""
from __future__ import annotations

import math
import weakref

import numpy as np

from protocol import frames
from protocol.constants import STANDARD_GRAVITY_M_S2
from protocol.frames import apply_axes, axis_map

ENU_NED = axis_map(frames.enu_to_ned)     # protocol.frames' conversions as signed axis maps
FLU_FRD = axis_map(frames.flu_to_frd)
# The autopilot turns its kinematic acceleration estimate back into the specific force it reports
# (HIGHRES_IMU) with PX4's gravity constant, the one the companion uses to undo it.
_G_M_S2 = STANDARD_GRAVITY_M_S2


def _rotate_inv(w, x, y, z, vx, vy, vz) -> list:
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


def _tuple(v):
    return tuple(v) if type(v) is list else v


class _Snapshot:
    """Per-update NED/FRD quantities shared by the encoders (plain floats: cheap to pack).
    `euler` and `geo` are computed on first use (only a few streams need them)."""
    __slots__ = ("t_s", "pos_ned", "vel_ned", "q_ned", "rates_frd", "acc_frd", "mag_frd", "_pos_enu",
                 "_home_geo", "_euler", "_geo")

    def __init__(self, t_s: float, pos_ned: tuple, vel_ned: tuple, q_ned: tuple, rates_frd: tuple,
                 acc_frd: tuple, mag_frd: tuple, pos_enu, home_geo: tuple):
        self.t_s, self.pos_ned, self.vel_ned, self.q_ned = t_s, pos_ned, vel_ned, q_ned
        self.rates_frd, self.acc_frd, self.mag_frd = rates_frd, acc_frd, mag_frd   # acc: specific force
        self._pos_enu, self._home_geo, self._euler, self._geo = pos_enu, home_geo, None, None

    @property
    def euler(self) -> tuple[float, float, float]:
        if self._euler is None:
            self._euler = euler_from_quat(self.q_ned)
        return self._euler

    @property
    def geo(self) -> tuple[float, float, float]:
        if self._geo is None:
            e, n, u = self._pos_enu
            self._geo = (frames.enu_to_geodetic((e, n, u), *self._home_geo) if math.isfinite(e + n + u)
                         else (math.nan, math.nan, math.nan))
        return self._geo

    def __eq__(self, other) -> bool:
        return isinstance(other, (_Snapshot, _RowSnapshot)) and all(
            _tuple(getattr(self, k)) == _tuple(getattr(other, k))
            for k in ("t_s", "pos_ned", "vel_ned", "q_ned", "euler", "rates_frd", "acc_frd", "mag_frd", "geo"))

    def __repr__(self) -> str:
        return f"_Snapshot(t_s={self.t_s}, pos_ned={self.pos_ned}, q_ned={self.q_ned})"


def _apply_rows(amap: tuple, rows: list) -> list:
    """`apply_axes(amap, r)` for every row (the same negations), in one comprehension."""
    (a, sa), (b, sb), (c, sc) = amap
    return [[r[a] if sa > 0 else -r[a], r[b] if sb > 0 else -r[b], r[c] if sc > 0 else -r[c]] for r in rows]


class _SwarmRows:
    """NED/FRD rows of every vehicle of one bank for one tick, from its batched estimate arrays
    (`bank.est`: pos_m, vel_m_s, acc_m_s2, quat_wxyz, rates_rad_s): one pass per tick for the
    whole swarm instead of small-array work per vehicle. Computed group by group on first use
    (pose: position/velocity; att: attitude/rates; imu: specific force/magnetometer), since most
    ticks stream only the 50 Hz pose and attitude. Same floats as the per-vehicle path (same
    operations in the same order; tests/test_links_sim.py compares them)."""
    __slots__ = ("t_s", "pos_ref", "q_ref", "_est", "_mag_enu", "_pose", "_att", "_imu", "_q_rows")

    def __init__(self, est, t_s: float, mag_enu):
        self.t_s, self.pos_ref, self.q_ref = t_s, est.pos_m, est.quat_wxyz
        self._est, self._mag_enu = est, mag_enu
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
            else:                       # row-wise, same floats as per vehicle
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
            if len(q) <= ROWS_FLOAT_MAX:
                mx, my, mz = self._mag_enu
                acc_frd, mag_frd = [], []
                for (w, x, y, z), (ax, ay, az) in zip(self._quat_rows(q), acc_a.tolist()):
                    acc_frd.append(apply_axes(FLU_FRD, _rotate_inv(w, x, y, z, ax, ay, az + _G_M_S2)))
                    mag_frd.append(apply_axes(FLU_FRD, _rotate_inv(w, x, y, z, mx, my, mz)))
                self._imu = (acc_frd, mag_frd)
            else:
                w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
                f = (acc_a[:, 0], acc_a[:, 1], acc_a[:, 2] + _G_M_S2)
                mag = [np.full(len(q), c) for c in self._mag_enu]
                self._imu = (frames.flu_to_frd(np.stack(_rotate_inv(w, x, y, z, *f), axis=-1)).tolist(),
                             frames.flu_to_frd(np.stack(_rotate_inv(w, x, y, z, *mag), axis=-1)).tolist())
        return self._imu


class _SwarmCache:
    """The rows of one bank's current tick, shared by the encoders of all its vehicles."""
    __slots__ = ("rows", "__weakref__")

    def __init__(self):
        self.rows: _SwarmRows | None = None

    def rows_at(self, est, t_s: float, mag_enu) -> _SwarmRows:
        """The rows at `t_s` (new ones on the first request of a tick or for new arrays)."""
        rows = self.rows
        if rows is None or rows.t_s != t_s or rows.pos_ref is not est.pos_m or rows.q_ref is not est.quat_wxyz:
            rows = self.rows = _SwarmRows(est, t_s, mag_enu)
        return rows

    @staticmethod
    def of(bank) -> "_SwarmCache | None":
        """The cache shared by `bank`'s encoders, or None if the bank has no batched estimate
        arrays (then each encoder uses `bank.estimate(i)`)."""
        est = getattr(bank, "est", None)
        if est is None or not all(hasattr(est, a) for a in _EST_ARRAYS):
            return None
        try:
            cache = _SWARM.get(bank)
        except TypeError:               # unhashable bank: no sharing
            return _SwarmCache()
        if cache is None:
            cache = _SWARM[bank] = _SwarmCache()
        return cache


class _RowSnapshot:
    """One vehicle's view of the swarm rows of a tick, with `_Snapshot`'s attributes (each row
    group is computed on first use, for all vehicles)."""
    __slots__ = ("t_s", "_rows", "_i", "_home_geo", "_euler", "_geo")

    def __init__(self, rows: _SwarmRows, i: int, home_geo: tuple):
        self.t_s, self._rows, self._i, self._home_geo = rows.t_s, rows, i, home_geo
        self._euler = self._geo = None

    pos_ned = property(lambda s: s._rows.pose()[1][s._i])
    vel_ned = property(lambda s: s._rows.pose()[2][s._i])
    _pos_enu = property(lambda s: s._rows.pose()[0][s._i])
    q_ned = property(lambda s: s._rows.att()[0][s._i])
    rates_frd = property(lambda s: s._rows.att()[1][s._i])
    acc_frd = property(lambda s: s._rows.imu()[0][s._i])     # specific force
    mag_frd = property(lambda s: s._rows.imu()[1][s._i])
    euler = _Snapshot.euler
    geo = _Snapshot.geo
    __eq__ = _Snapshot.__eq__
    __repr__ = _Snapshot.__repr__


ROWS_FLOAT_MAX = 64      # swarms up to this size: rows in plain floats; larger: numpy over (N,) arrays
_EST_ARRAYS = ("pos_m", "vel_m_s", "acc_m_s2", "quat_wxyz", "rates_rad_s")
_SWARM: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
