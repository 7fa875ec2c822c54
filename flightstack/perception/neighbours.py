"""Neighbour tracking from LiDAR returns (the robot's own processing; never imports sim).

Pipeline per scan (the paper: KD-tree clustering of the reflective returns, one filter per cluster):
1. cluster the scan's points: pairs closer than cluster_radius_m (compiled sort-and-sweep;
   scipy cKDTree.query_pairs for very large scans) + connected components of that pair graph
   (single linkage: points closer than the radius chain into one robot);
2. cluster centroid -> robot centre: the returns come from the near half of the reflector, so the
   centroid is pushed back along the line of sight by `centroid_offset_m` ((2/3) of the reflector
   radius for the geometric sensor); then made absolute with the robot's own position estimate;
3. associate measurements to tracks with minimum total Euclidean distance to the predicted
   positions (everyone's nearest when those are distinct - then that is the optimum - else scipy
   linear_sum_assignment); pairs beyond `gate_m` rejected;
4. a constant-velocity Kalman filter per track, state [x, y, z, vx, vy, vz], white-noise
   acceleration (filterpy Q_discrete_white_noise, variance `accel_var`), position measurement with
   sigma `meas_sigma_m`. Unmatched measurements start tentative tracks, confirmed after
   `confirm_hits` updates; tracks unseen for `timeout_s` (tentative: `tentative_timeout_s`) are
   deleted; of two tracks closer than `merge_m` the younger goes.
Output: confirmed tracks within `range_m` of the robot, as control.types.Neighbour (absolute ENU;
`age_s` = time since the track's last LiDAR update), built once per update.

Backends: "batched" (default) runs the whole update - steps 1-4, track aging and the output
selection - in one compiled call (`track_kernels.track_step`; scans or track tables beyond
SWEEP_MAX_POINTS take the stepwise path); "stepwise" runs the steps above one by one from Python,
all tracks' predict/update in compiled loops (`kernels.py`) with the equations
filterpy.kalman.KalmanFilter uses (x = F x, P = F P F' + Q; K = P H' S^-1, Joseph-form covariance
update); "filterpy" runs one filterpy KalmanFilter step per track. batched equals stepwise bit for
bit (tests/test_perception_compiled.py) at about half its cost per frame; filterpy agrees to 1e-9
(tests/test_perception.py) at ~1 ms per scan for 40 neighbours.
"""
from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from flightstack.control.types import Neighbour
from flightstack.perception.kernels import (apply_assignment, close_pairs, cluster_labels, cluster_sums, cv_predict,
                                           cv_update_rows, nearest_assignment, scan_centres)
from protocol.constants import REFLECTOR_RADIUS_M
from protocol.messages import LidarScan
from flightstack.perception.track_kernels import NEEDS_ASSIGNMENT, track_finish, track_step

_H = np.hstack([np.eye(3), np.zeros((3, 3))])
_I6 = np.eye(6)
_NO_POINTS = np.zeros((0, 3))


_COLUMNS = ("ids", "x", "P", "born_t_s", "last_t_s", "hits", "confirmed")


def _table_column(name: str) -> property:
    """A track-table column: the rows in use of buffer `name` (a view)."""
    return property(lambda self: getattr(self, name)[:self._n])


def cv_model(dt_s: float, accel_var: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity transition F and filterpy's white-noise process noise Q for state
    [x, y, z, vx, vy, vz] (cached: the control loop's dt repeats)."""
    key = (round(dt_s, 9), accel_var)
    hit = _CV_CACHE.get(key)
    if hit is None:
        f = np.eye(6)
        f[:3, 3:] = np.eye(3) * dt_s
        q = Q_discrete_white_noise(dim=2, dt=dt_s, var=accel_var, block_size=3, order_by_dim=False)
        hit = _CV_CACHE[key] = (f, q)
        if len(_CV_CACHE) > 64:
            _CV_CACHE.pop(next(iter(_CV_CACHE)))
    return hit


_CV_CACHE: dict = {}
SWEEP_MAX_POINTS = 2048       # clustering / merge check: sort-and-sweep pairs up to this many, KD-tree above


def connected_labels(k: int, pairs: np.ndarray) -> tuple[np.ndarray, int]:
    """Connected components of k nodes joined by `pairs` (m, 2): (labels 0..n-1, n), labels in the
    order of each component's smallest node. Compiled union-find (`kernels.cluster_labels`); equals
    scipy.sparse.csgraph.connected_components' partition (the test checks) at ~1 us per scan."""
    pairs = np.ascontiguousarray(pairs, dtype=np.int64).reshape(-1, 2)
    labels, n = cluster_labels(int(k), pairs)
    return labels, int(n)


def cluster_points(points_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, int]:
    """Single-linkage clusters of a scan: (labels (k,), number of clusters). The pairs closer than
    radius_m come from a compiled sort-and-sweep (`kernels.close_pairs`; a KD-tree beyond
    SWEEP_MAX_POINTS returns) - the same pairs, so the same clusters; a KD-tree costs ~10x more on
    the few hundred returns of a scan."""
    k = len(points_m)
    if k == 0:
        return np.zeros(0, dtype=np.int64), 0
    if k <= SWEEP_MAX_POINTS:
        return connected_labels(k, close_pairs(np.ascontiguousarray(points_m, dtype=float), float(radius_m)))
    return connected_labels(k, cKDTree(points_m).query_pairs(radius_m, output_type="ndarray"))


def cluster_centres(points_m: np.ndarray, radius_m: float, centroid_offset_m: float) -> np.ndarray:
    """(c, 3) estimated robot centres (relative, same frame as the points) from a scan."""
    if 0 < len(points_m) <= SWEEP_MAX_POINTS:     # the same steps, compiled into one call
        return scan_centres(np.ascontiguousarray(points_m, dtype=float), float(radius_m), float(centroid_offset_m))
    labels, n = cluster_points(points_m, radius_m)
    if n == 0:
        return np.zeros((0, 3))
    cen, counts = cluster_sums(np.ascontiguousarray(points_m, dtype=float), labels, n)
    cen /= counts[:, None]
    d = np.sqrt(np.einsum("ij,ij->i", cen, cen))[:, None]
    return cen * (1.0 + centroid_offset_m / np.maximum(d, 1e-6))


class NeighbourTracker:
    """Clusters LiDAR returns and tracks each neighbour with a constant-velocity Kalman filter."""

    def __init__(self, range_m: float, *, cluster_radius_m: float = 0.4,
                 centroid_offset_m: float = 2.0 / 3.0 * REFLECTOR_RADIUS_M, meas_sigma_m: float = 0.05,
                 accel_var: float = 1.0, init_speed_sigma_m_s: float = 2.0, gate_m: float = 0.8,
                 confirm_hits: int = 3, timeout_s: float = 0.5, tentative_timeout_s: float = 0.25,
                 merge_m: float = 0.3, backend: str = "batched"):
        if backend not in ("batched", "stepwise", "filterpy"):
            raise ValueError(f"backend must be 'batched', 'stepwise' or 'filterpy', got {backend!r}")
        self.range_m = float(range_m)
        self.cluster_radius_m = float(cluster_radius_m)
        self.centroid_offset_m = float(centroid_offset_m)
        self.meas_sigma_m = float(meas_sigma_m)
        self.accel_var = float(accel_var)
        self.init_speed_sigma_m_s = float(init_speed_sigma_m_s)
        self.gate_m = float(gate_m)
        self.confirm_hits = int(confirm_hits)
        self.timeout_s = float(timeout_s)
        self.tentative_timeout_s = float(tentative_timeout_s)
        self.merge_m = float(merge_m)
        self.backend = backend
        self._r = np.eye(3) * self.meas_sigma_m ** 2
        self._cfg_key = self._cfg_vec = None          # the compiled update's parameters: see _cfg
        # Track table (row = track): state, covariance, bookkeeping, in buffers of which the first
        # _n rows are in use (the attributes ids, x, P, ... are views of those rows).
        self._n = 0
        self._ids = np.zeros(0, dtype=np.int64)
        self._x = np.zeros((0, 6))
        self._P = np.zeros((0, 6, 6))
        self._born_t_s = np.zeros(0)
        self._last_t_s = np.zeros(0)
        self._hits = np.zeros(0, dtype=np.int64)
        self._confirmed = np.zeros(0, dtype=bool)
        self._z, self._sel_ids = np.zeros((0, 3)), np.zeros(0, dtype=np.int64)   # compiled path's outputs
        self._next_id = 1
        self._t_s: float | None = None
        self._own = np.zeros(3)
        self._kf = KalmanFilter(dim_x=6, dim_z=3) if backend == "filterpy" else None
        self._out: list[Neighbour] | None = None    # neighbours() of the current track table

    ids = _table_column("_ids")
    x = _table_column("_x")
    P = _table_column("_P")
    born_t_s = _table_column("_born_t_s")
    last_t_s = _table_column("_last_t_s")
    hits = _table_column("_hits")
    confirmed = _table_column("_confirmed")

    @property
    def n_tracks(self) -> int:
        return self._n

    def _reserve(self, rows: int) -> None:
        """Room for `rows` tracks in the table buffers and the selection's id buffer (doubling)."""
        if len(self._sel_ids) < rows:
            self._sel_ids = np.zeros(max(rows, 2 * len(self._sel_ids), 16), dtype=np.int64)
        cap = len(self._ids)
        if rows <= cap:
            return
        cap = max(rows, 2 * cap, 16)
        n = self._n
        for name, shape, dtype in (("_ids", (), np.int64), ("_x", (6,), float), ("_P", (6, 6), float),
                                   ("_born_t_s", (), float), ("_last_t_s", (), float), ("_hits", (), np.int64),
                                   ("_confirmed", (), bool)):
            buf = np.zeros((cap,) + shape, dtype=dtype)
            buf[:n] = getattr(self, name)[:n]
            setattr(self, name, buf)

    # -- Kalman filter steps -------------------------------------------------------------------
    def predict(self, t_s: float) -> None:
        """Propagate every track to t_s (no measurement)."""
        self._out = None
        if self._t_s is None or t_s <= self._t_s:
            self._t_s = t_s if self._t_s is None else self._t_s
            return
        dt = t_s - self._t_s
        self._t_s = t_s
        if not len(self.ids):
            return
        f, q = cv_model(dt, self.accel_var)
        if self._kf is not None:
            for r in range(len(self.ids)):
                self._kf.x, self._kf.P = self.x[r].copy(), self.P[r].copy()
                self._kf.predict(F=f, Q=q)
                self.x[r], self.P[r] = self._kf.x, self._kf.P
            return
        cv_predict(self.x, self.P, f, q)

    def _update_rows(self, rows: np.ndarray, z: np.ndarray) -> None:
        """Position measurement z[j] for track row rows[j]."""
        if self._kf is not None:
            self._kf.H, self._kf.R = _H, self._r
            for r, zz in zip(rows, z):
                self._kf.x, self._kf.P = self.x[r].copy(), self.P[r].copy()
                self._kf.update(zz)
                self.x[r], self.P[r] = self._kf.x, self._kf.P
            return
        cv_update_rows(self.x, self.P, np.ascontiguousarray(rows, dtype=np.int64),
                       np.ascontiguousarray(z, dtype=float), self._r)

    def _cfg(self) -> np.ndarray:
        """track_kernels' cfg vector, rebuilt when a parameter changes (they are public, and the
        stepwise path reads them live)."""
        key = (self.cluster_radius_m, self.centroid_offset_m, self.gate_m, self.confirm_hits, self.timeout_s,
               self.tentative_timeout_s, self.merge_m, self.range_m, self.meas_sigma_m, self.init_speed_sigma_m_s)
        if key != self._cfg_key:
            self._cfg_key = key
            self._cfg_vec = np.array(key[:8] + (self.meas_sigma_m ** 2, self.init_speed_sigma_m_s ** 2), dtype=float)
        return self._cfg_vec

    # -- main entry ---------------------------------------------------------------------------
    def update(self, scan: LidarScan | None, own_position_m, t_s: float | None = None) -> list[Neighbour]:
        """Process one scan (None: just coast to t_s) and return the confirmed neighbours."""
        t = float(scan.t_s if scan is not None else t_s if t_s is not None else self._t_s or 0.0)
        own = np.asarray(own_position_m, dtype=float).reshape(3)
        self._out = None
        if self.backend == "batched":
            pts = _NO_POINTS if scan is None else np.asarray(scan.points_m, dtype=float).reshape(-1, 3)
            if len(pts) <= SWEEP_MAX_POINTS and self._n + len(pts) <= SWEEP_MAX_POINTS:
                return self._update_compiled(pts, own, t)
        self.predict(t)
        if not math.isfinite(float(own.sum())):     # a NaN or inf anywhere makes the sum so
            scan = None                       # no own position: cannot place returns, coast
        else:
            self._own = own.copy()
        if scan is not None:
            pts = np.asarray(scan.points_m, dtype=float).reshape(-1, 3)
            if not math.isfinite(float(pts.sum())):
                pts = pts[np.isfinite(pts).all(axis=1)]    # drop corrupt returns
            z = cluster_centres(pts, self.cluster_radius_m, self.centroid_offset_m) + self._own
            self._associate(z, t)
        self._prune(t)
        return self.neighbours()

    def _update_compiled(self, pts: np.ndarray, own: np.ndarray, t: float) -> list[Neighbour]:
        """The whole update in one compiled call (`track_kernels.track_step`): the same steps
        and numbers as the Python path below (predict, _associate, _prune, neighbours)."""
        prev, predict, f, q = self._t_s, False, _I6, _I6
        if prev is None or t <= prev:
            self._t_s = t if prev is None else prev
        else:
            self._t_s = t
            if self._n:
                f, q = cv_model(t - prev, self.accel_var)
                predict = True
        self._reserve(self._n + len(pts))
        if len(self._z) < len(pts):
            self._z = np.zeros((max(len(pts), 2 * len(self._z)), 3))
        if not pts.flags.c_contiguous:
            pts = np.ascontiguousarray(pts)
        cfg = self._cfg()
        tab = (self._ids, self._x, self._P, self._born_t_s, self._last_t_s, self._hits, self._confirmed)
        status, n, next_id, sel, c = track_step(*tab, self._n, self._next_id, predict, f, q, pts, own, self._own, t,
                                                self._t_s, cfg, self._r, self._z, self._sel_ids)
        if status == NEEDS_ASSIGNMENT:
            x, z = self._x[:n], self._z[:c].copy()
            cost = np.linalg.norm(x[:, None, :3] - z[None, :, :], axis=2)
            rows, cols = linear_sum_assignment(cost)
            n, next_id, sel = track_finish(*tab, n, next_id, z, rows.astype(np.int64), cols.astype(np.int64),
                                           cost[rows, cols], t, self._t_s, self._own, cfg, self._r, self._sel_ids)
        self._n, self._next_id = n, next_id
        self._out = list(map(Neighbour, self._sel_ids[:len(sel)].tolist(), list(sel[:, :3]), list(sel[:, 3:6]),
                             sel[:, 6].tolist()))
        return list(self._out)

    def _associate(self, z: np.ndarray, t: float) -> None:
        self._out = None
        used = np.zeros(len(z), dtype=bool)
        if len(self.ids) and len(z):
            # Hungarian assignment on distance; when everyone's nearest is distinct that is the
            # optimum already (the usual case: neighbours are metres apart, gate 0.8 m).
            rows, cols, dist, simple = nearest_assignment(self.x, z)
            if not simple:
                cost = np.linalg.norm(self.x[:, None, :3] - z[None, :, :], axis=2)
                rows, cols = linear_sum_assignment(cost)
                dist = cost[rows, cols]
            if self._kf is None:
                apply_assignment(self.x, self.P, self.hits, self.last_t_s, self.confirmed, rows, cols, dist, z,
                                 self._r, self.gate_m, t, self.confirm_hits, used)
            else:
                ok = dist <= self.gate_m
                rows, cols = rows[ok], cols[ok]
                if len(rows):
                    self._update_rows(rows, z[cols])
                    self.hits[rows] += 1
                    self.last_t_s[rows] = t
                    self.confirmed[rows] |= self.hits[rows] >= self.confirm_hits
                    used[cols] = True
        new = z[~used]
        if len(new):
            m = len(new)
            p0 = np.diag([self.meas_sigma_m ** 2] * 3 + [self.init_speed_sigma_m_s ** 2] * 3)
            ids = np.arange(self._next_id, self._next_id + m)
            self._next_id += m
            self._set_table(ids=np.r_[self.ids, ids], x=np.r_[self.x, np.c_[new, np.zeros((m, 3))]],
                            P=np.ascontiguousarray(np.concatenate([self.P, np.tile(p0, (m, 1, 1))])),
                            born_t_s=np.r_[self.born_t_s, np.full(m, t)], last_t_s=np.r_[self.last_t_s, np.full(m, t)],
                            hits=np.r_[self.hits, np.ones(m, dtype=np.int64)],
                            confirmed=np.r_[self.confirmed, np.full(m, self.confirm_hits <= 1)])

    def _set_table(self, **columns: np.ndarray) -> None:
        """Replace the whole track table (every column, equal lengths) by these arrays."""
        for name in _COLUMNS:
            setattr(self, "_" + name, columns[name])
        self._n = len(columns["ids"])

    def _keep(self, mask: np.ndarray) -> None:
        self._out = None
        self._set_table(**{name: getattr(self, name)[mask] for name in _COLUMNS})

    def _prune(self, t: float) -> None:
        if not len(self.ids):
            return
        limit = np.where(self.confirmed, self.timeout_s, self.tentative_timeout_s)
        alive = t - self.last_t_s <= limit
        if not alive.all():
            self._keep(alive)
        m = len(self.ids)
        if m < 2:
            return
        # Duplicate tracks on one robot (e.g. a cluster split for a scan): keep the older one.
        pos = np.ascontiguousarray(self.x[:, :3])
        close = (close_pairs(pos, self.merge_m) if m <= SWEEP_MAX_POINTS
                 else cKDTree(pos).query_pairs(self.merge_m, output_type="ndarray"))
        if len(close):
            rank = np.lexsort((self.ids, self.born_t_s, ~self.confirmed))   # best first
            order = np.empty(len(rank), dtype=np.int64)
            order[rank] = np.arange(len(rank))
            drop = np.zeros(len(self.ids), dtype=bool)
            for a, b in sorted(close.tolist(), key=lambda ab: min(order[ab[0]], order[ab[1]])):
                if drop[a] or drop[b]:
                    continue
                drop[a if order[a] > order[b] else b] = True
            self._keep(~drop)

    def neighbours(self) -> list[Neighbour]:
        """Confirmed tracks within range_m of the last own position, in track-id order. Built once
        per update (cached until the tracks change); each call returns a new list, and the
        Neighbour arrays are views into a fresh copy, never into the track table."""
        if self._out is None:
            t = self._t_s if self._t_s is not None else 0.0
            d = self.x[:, :3] - self._own
            ok = self.confirmed & (np.einsum("ij,ij->i", d, d) <= self.range_m * self.range_m)
            xs = self.x[ok]
            self._out = list(map(Neighbour, self.ids[ok].tolist(), list(xs[:, :3]), list(xs[:, 3:]),
                                 (t - self.last_t_s[ok]).tolist()))
        return list(self._out)
