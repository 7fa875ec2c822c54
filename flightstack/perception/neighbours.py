"""Neighbour tracking from LiDAR returns (the robot's own processing; never imports sim).

Pipeline per scan (the paper: clustering of the reflective returns, one filter per cluster):
1. cluster the scan's points: pairs closer than cluster_radius_m (sort-and-sweep) + connected
   components of that pair graph (single linkage: points closer than the radius chain into one
   robot);
2. cluster centroid -> robot centre: the returns come from the near half of the reflector, so the
   centroid is pushed back along the line of sight by `centroid_offset_m` ((2/3) of the reflector
   radius for the geometric sensor); then made absolute with the robot's own position estimate;
3. associate measurements to tracks with minimum total Euclidean distance to the predicted
   positions (everyone's nearest when those are distinct - then that is the optimum - else scipy
   linear_sum_assignment); pairs beyond `gate_m` rejected;
4. a constant-velocity Kalman filter per track, state [x, y, z, vx, vy, vz], white-noise
   acceleration (variance `accel_var`), position measurement with sigma `meas_sigma_m`. Unmatched
   measurements start tentative tracks, confirmed after `confirm_hits` updates once the filter's
   velocity standard deviation is at most `confirm_vel_sigma_m_s` (the law damps on the
   neighbours' velocities: at 50 Hz scans 3 hits leave it at 1.3 m/s of the 2 m/s prior, at
   16.7 Hz at 0.6 m/s; 0.5 m/s takes 7 hits at 50 Hz, 4 at 16.7 Hz); tracks unseen for
   `timeout_s` (tentative: `tentative_timeout_s`) are deleted; of two tracks closer than
   `merge_m` the younger goes.
Output: confirmed tracks within `range_m` of the robot, as control.types.Neighbour (absolute ENU;
`age_s` = time since the track's last LiDAR update), built once per update.

The whole update - steps 1-4, track aging and the output selection - is one compiled call
(`track_kernels.track_step`) on a track table in preallocated buffers.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from flightstack.control.types import Neighbour, Neighbours
from flightstack.perception.kernels import cv_model, pack_record
from flightstack.perception.track_kernels import (NEEDS_ASSIGNMENT, TRACK_PARAMS, Selection, TrackTable, track_finish,
                                                 track_step)
from protocol.constants import REFLECTOR_RADIUS_M
from protocol.messages import LidarScan

_I6 = np.eye(6)
_NO_POINTS = np.zeros((0, 3))


class NeighbourTracker:
    """Clusters LiDAR returns and tracks each neighbour with a constant-velocity Kalman filter.
    The tuning attributes (range_m ... merge_m) may be changed between updates."""

    def __init__(self, range_m: float, *, cluster_radius_m: float = 0.4,
                 centroid_offset_m: float = 2.0 / 3.0 * REFLECTOR_RADIUS_M, meas_sigma_m: float = 0.05,
                 accel_var: float = 1.0, init_speed_sigma_m_s: float = 2.0, gate_m: float = 0.8,
                 confirm_hits: int = 3, confirm_vel_sigma_m_s: float = 0.5, timeout_s: float = 0.5,
                 tentative_timeout_s: float = 0.25,
                 merge_m: float = 0.3):
        self.range_m = float(range_m)
        self.cluster_radius_m = float(cluster_radius_m)
        self.centroid_offset_m = float(centroid_offset_m)
        self.meas_sigma_m = float(meas_sigma_m)
        self.accel_var = float(accel_var)
        self.init_speed_sigma_m_s = float(init_speed_sigma_m_s)
        self.gate_m = float(gate_m)
        self.confirm_hits = int(confirm_hits)
        self.confirm_vel_sigma_m_s = float(confirm_vel_sigma_m_s)
        self.timeout_s = float(timeout_s)
        self.tentative_timeout_s = float(tentative_timeout_s)
        self.merge_m = float(merge_m)
        self._params_key: tuple | None = None
        self._params: np.ndarray | None = None    # one TRACK_PARAMS record
        self._r = np.zeros((3, 3))
        self._n = 0                               # rows of the table in use
        self._table = TrackTable.empty(0)
        self._sel = Selection.empty(0)
        self._z = np.zeros((0, 3))                # measurements handed out for the assignment
        self._next_id = 1
        self._t_s: float | None = None
        self._own = np.zeros(3)                   # last finite own position
        self._out: list[Neighbour] = []

    @property
    def n_tracks(self) -> int:
        return self._n

    @property
    def tracks(self) -> TrackTable:
        """The current tracks (tentative ones too): views of the table's rows in use."""
        return self._table.rows(self._n)

    def neighbours(self) -> list[Neighbour]:
        """The neighbours the last update reported (a new list; [] before the first update)."""
        return self._out.copy()

    def _track_params(self) -> tuple[np.ndarray, np.ndarray]:
        """track_step's parameters and measurement covariance, re-packed when a tuning attribute changed."""
        key = (self.cluster_radius_m, self.centroid_offset_m, self.gate_m, self.confirm_hits,
               self.confirm_vel_sigma_m_s, self.timeout_s,
               self.tentative_timeout_s, self.merge_m, self.range_m, self.meas_sigma_m, self.init_speed_sigma_m_s)
        if key != self._params_key:
            self._params_key = key
            self._params = pack_record(
                TRACK_PARAMS, cluster_radius_m=float(self.cluster_radius_m), centroid_offset_m=float(self.centroid_offset_m),
                gate_m=float(self.gate_m), confirm_hits=int(self.confirm_hits),
                confirm_vel_var=float(self.confirm_vel_sigma_m_s ** 2), timeout_s=float(self.timeout_s),
                tentative_timeout_s=float(self.tentative_timeout_s), merge_m=float(self.merge_m),
                range_m=float(self.range_m), p0_pos_var=float(self.meas_sigma_m ** 2),
                p0_vel_var=float(self.init_speed_sigma_m_s ** 2))
            self._r = np.eye(3) * self.meas_sigma_m ** 2
        return self._params, self._r

    def _reserve(self, rows: int) -> None:
        """Room for `rows` tracks in the table and the selection (doubling)."""
        cap = len(self._table.track_id)
        if rows <= cap:
            return
        cap = max(rows, 2 * cap, 16)
        grown = TrackTable.empty(cap)
        for new, old in zip(grown, self._table):
            new[:self._n] = old[:self._n]
        self._table, self._sel = grown, Selection.empty(cap)

    def update(self, scan: LidarScan | None, own_position_m, t_s: float | None = None) -> list[Neighbour]:
        """Process one scan (None: just coast to t_s) and return the confirmed neighbours. Returns
        with a non-finite coordinate are dropped; a non-finite own position makes the scan unusable
        (the tracks coast)."""
        t = float(scan.t_s if scan is not None else t_s if t_s is not None else self._t_s or 0.0)
        own = own_position_m
        if type(own) is not np.ndarray or own.dtype != np.float64 or own.shape != (3,):
            own = np.asarray(own_position_m, dtype=float).reshape(3)
        pts = _NO_POINTS if scan is None else scan.points_m
        if (type(pts) is not np.ndarray or pts.dtype != np.float64 or pts.ndim != 2 or pts.shape[1] != 3
                or not pts.flags.c_contiguous):      # the sensors' own (n, 3) float64 arrays pass as they are
            pts = np.ascontiguousarray(np.asarray(pts, dtype=float).reshape(-1, 3))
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
        prm, r = self._track_params()
        tab, sel = self._table, self._sel
        status, n, next_id, k = track_step(*tab, self._n, self._next_id, predict, f, q, pts, own, self._own, t,
                                           self._t_s, prm, r, self._z, *sel)
        if status == NEEDS_ASSIGNMENT:
            x, z = tab.x[:n], self._z[:k].copy()
            cost = np.linalg.norm(x[:, None, :3] - z[None, :, :], axis=2)
            rows, cols = linear_sum_assignment(cost)
            n, next_id, k = track_finish(*tab, n, next_id, z, rows.astype(np.int64), cols.astype(np.int64),
                                         cost[rows, cols], t, self._t_s, self._own, prm, r, *sel)
        self._n, self._next_id = n, next_id
        ids = sel.track_id[:k].copy()
        pos, vel = np.ascontiguousarray(sel.x[:k, :3]), np.ascontiguousarray(sel.x[:k, 3:])   # copies: the Neighbours' arrays are row views
        out = Neighbours(map(Neighbour, ids.tolist(), pos, vel, sel.age_s[:k].tolist()))
        out.track_ids, out.positions_m, out.velocities_m_s = ids, pos, vel
        self._out = out
        return out.copy()
