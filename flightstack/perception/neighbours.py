"""Neighbour tracking from LiDAR returns (the robot's own processing; never imports sim).

Pipeline per scan (the paper: KD-tree clustering of the reflective returns, one tracked filter per
cluster):
1. cluster the scan's points with scipy cKDTree.query_pairs(cluster_radius_m) + connected
   components (single linkage: points closer than the radius chain into one robot);
2. cluster centroid -> robot centre: the returns come from the near half of the reflector, so the
   centroid is pushed back along the line of sight by `centroid_offset_m` ((2/3) of the reflector
   radius for the geometric sensor); then made absolute with the robot's own position estimate;
3. associate measurements to tracks (scipy linear_sum_assignment on Euclidean distance to the
   predicted positions, pairs beyond `gate_m` rejected);
4. one filterpy KalmanFilter per track, constant-velocity model [x, y, z, vx, vy, vz] with
   white-noise acceleration (variance `accel_var`); unmatched measurements start tentative tracks,
   confirmed after `confirm_hits` updates; tracks unseen for `timeout_s` (tentative:
   `tentative_timeout_s`) are deleted; of two tracks closer than `merge_m` the younger goes.
Output: confirmed tracks within `range_m` of the robot, as control.types.Neighbour (absolute ENU;
`age_s` = time since the track's last LiDAR update).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from flightstack.control.types import Neighbour
from flightstack.perception.messages import REFLECTOR_RADIUS_M, LidarScan

_H = np.hstack([np.eye(3), np.zeros((3, 3))])


def cluster_points(points_m: np.ndarray, radius_m: float) -> tuple[np.ndarray, int]:
    """Single-linkage clusters: (labels (k,), number of clusters)."""
    k = len(points_m)
    if k == 0:
        return np.zeros(0, dtype=np.int64), 0
    pairs = cKDTree(points_m).query_pairs(radius_m, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(k, k))
    n, labels = connected_components(graph, directed=False)
    return labels, n


def cluster_centres(points_m: np.ndarray, radius_m: float, centroid_offset_m: float) -> np.ndarray:
    """(c, 3) estimated robot centres (relative, same frame as the points) from a scan."""
    labels, n = cluster_points(points_m, radius_m)
    if n == 0:
        return np.zeros((0, 3))
    counts = np.bincount(labels, minlength=n).astype(float)
    cen = np.stack([np.bincount(labels, weights=points_m[:, a], minlength=n) for a in range(3)], axis=1)
    cen /= counts[:, None]
    d = np.linalg.norm(cen, axis=1, keepdims=True)
    return cen * (1.0 + centroid_offset_m / np.maximum(d, 1e-6))


@dataclass
class _Track:
    track_id: int
    kf: KalmanFilter
    born_t_s: float
    last_update_t_s: float
    hits: int = 1
    confirmed: bool = False


class NeighbourTracker:
    """Clusters LiDAR returns and tracks each neighbour with a constant-velocity Kalman filter."""

    def __init__(self, range_m: float, *, cluster_radius_m: float = 0.4,
                 centroid_offset_m: float = 2.0 / 3.0 * REFLECTOR_RADIUS_M, meas_sigma_m: float = 0.05,
                 accel_var: float = 1.0, init_speed_sigma_m_s: float = 2.0, gate_m: float = 0.8,
                 confirm_hits: int = 3, timeout_s: float = 0.5, tentative_timeout_s: float = 0.25,
                 merge_m: float = 0.3):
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
        self.tracks: list[_Track] = []
        self._next_id = 1
        self._t_s: float | None = None
        self._own = np.zeros(3)
        self._r = np.eye(3) * self.meas_sigma_m ** 2

    # -- filter plumbing -------------------------------------------------------------------------
    def _new_track(self, z: np.ndarray, t_s: float) -> _Track:
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.x = np.concatenate([z, np.zeros(3)])
        kf.P = np.diag([self.meas_sigma_m ** 2] * 3 + [self.init_speed_sigma_m_s ** 2] * 3)
        kf.H = _H
        kf.R = self._r
        tr = _Track(self._next_id, kf, t_s, t_s, confirmed=self.confirm_hits <= 1)
        self._next_id += 1
        return tr

    def predict(self, t_s: float) -> None:
        """Propagate every track to t_s (no measurement)."""
        if self._t_s is None:
            self._t_s = t_s
            return
        dt = t_s - self._t_s
        if dt <= 0:
            return
        f = np.eye(6)
        f[:3, 3:] = np.eye(3) * dt
        q = Q_discrete_white_noise(dim=2, dt=dt, var=self.accel_var, block_size=3, order_by_dim=False)
        for tr in self.tracks:
            tr.kf.predict(F=f, Q=q)
        self._t_s = t_s

    # -- main entry ---------------------------------------------------------------------------
    def update(self, scan: LidarScan | None, own_position_m, t_s: float | None = None) -> list[Neighbour]:
        """Process one scan (None: just coast to t_s) and return the confirmed neighbours."""
        t = float(scan.t_s if scan is not None else t_s if t_s is not None else self._t_s or 0.0)
        self._own = np.asarray(own_position_m, dtype=float).reshape(3)
        self.predict(t)
        if scan is not None:
            pts = np.asarray(scan.points_m, dtype=float).reshape(-1, 3)
            z = cluster_centres(pts, self.cluster_radius_m, self.centroid_offset_m) + self._own
            self._associate(z, t)
        self._prune(t)
        return self.neighbours()

    def _associate(self, z: np.ndarray, t: float) -> None:
        used = np.zeros(len(z), dtype=bool)
        if self.tracks and len(z):
            pred = np.array([tr.kf.x[:3] for tr in self.tracks])
            cost = np.linalg.norm(pred[:, None, :] - z[None, :, :], axis=2)
            rows, cols = linear_sum_assignment(cost)
            for r, c in zip(rows, cols):
                if cost[r, c] <= self.gate_m:
                    tr = self.tracks[r]
                    tr.kf.update(z[c])
                    tr.hits += 1
                    tr.last_update_t_s = t
                    tr.confirmed = tr.confirmed or tr.hits >= self.confirm_hits
                    used[c] = True
        for c in np.flatnonzero(~used):
            self.tracks.append(self._new_track(z[c], t))

    def _prune(self, t: float) -> None:
        keep = []
        for tr in self.tracks:
            limit = self.timeout_s if tr.confirmed else self.tentative_timeout_s
            if t - tr.last_update_t_s <= limit:
                keep.append(tr)
        # Duplicate tracks on one robot (e.g. a cluster split for a scan): keep the older one.
        keep.sort(key=lambda tr: (not tr.confirmed, tr.born_t_s, tr.track_id))
        out: list[_Track] = []
        for tr in keep:
            if all(np.linalg.norm(tr.kf.x[:3] - o.kf.x[:3]) > self.merge_m for o in out):
                out.append(tr)
        self.tracks = out

    def neighbours(self) -> list[Neighbour]:
        """Confirmed tracks within range_m of the last own position, sorted by track id."""
        t = self._t_s if self._t_s is not None else 0.0
        res = []
        for tr in sorted(self.tracks, key=lambda x: x.track_id):
            if tr.confirmed and np.linalg.norm(tr.kf.x[:3] - self._own) <= self.range_m:
                res.append(Neighbour(tr.track_id, tr.kf.x[:3].copy(), tr.kf.x[3:].copy(),
                                     age_s=float(t - tr.last_update_t_s)))
        return res
