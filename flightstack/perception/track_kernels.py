"""One compiled neighbour-tracker update per scan (numba): predict, clustering, association,
Kalman updates, new tracks, track aging, duplicate merge and the range selection in one call.

Per robot per frame a tracker written as a dozen small kernel and numpy calls pays their fixed
dispatch cost, not arithmetic; `track_step` does all the steps in one call. The track table
(`TrackTable`) and the reported selection (`Selection`) live in preallocated buffers (row =
track, rows 0..n-1 in use) that the kernel updates in place; the parameters come as one
`TRACK_PARAMS` record.

Only the rare non-trivial assignment (two tracks' nearest measurements collide) leaves the
kernel: `track_step` then returns status NEEDS_ASSIGNMENT with the measurements, the caller
solves it with scipy's linear_sum_assignment and finishes with `track_finish`.
All deterministic (no fastmath, no parallel); compiled once and cached next to this file.
numba's cache only watches this file; the kernels.py helpers compiled into it (_update_row,
close_pairs, cv_predict, nearest_assignment, scan_centres) are covered by
protocol.jit_cache.refresh_if_stale at import (an edited kernels.py makes this file recompile).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from flightstack.perception import kernels as _helpers
from flightstack.perception.kernels import UPDATE_WS, _update_row, close_pairs, cv_predict, nearest_assignment, scan_centres
from protocol.jit_cache import refresh_if_stale

refresh_if_stale(__file__, _helpers.__file__)

DONE, NEEDS_ASSIGNMENT = 0, 1


class TrackTable(NamedTuple):
    """The tracks, one row each (buffers: rows 0..n-1 in use, kept in track-id order)."""
    track_id: np.ndarray     # (cap,) int64, unique, increasing with birth
    x: np.ndarray            # (cap, 6) state [position, velocity], ENU, m and m/s
    P: np.ndarray            # (cap, 6, 6) state covariance
    born_t_s: np.ndarray     # (cap,) time of the first measurement
    last_t_s: np.ndarray     # (cap,) time of the last measurement
    hits: np.ndarray         # (cap,) int64 measurements so far
    confirmed: np.ndarray    # (cap,) bool: hits reached the confirm_hits parameter

    @classmethod
    def empty(cls, cap: int) -> "TrackTable":
        return cls(np.zeros(cap, dtype=np.int64), np.zeros((cap, 6)), np.zeros((cap, 6, 6)), np.zeros(cap),
                   np.zeros(cap), np.zeros(cap, dtype=np.int64), np.zeros(cap, dtype=np.bool_))

    def rows(self, n: int) -> "TrackTable":
        """Views of the first n rows."""
        return TrackTable(*(col[:n] for col in self))


class Selection(NamedTuple):
    """The reported tracks (confirmed, within range), rows 0..k-1 in use, in track-id order."""
    track_id: np.ndarray     # (cap,) int64
    x: np.ndarray            # (cap, 6) [position, velocity]
    age_s: np.ndarray        # (cap,) time since the track's last measurement

    @classmethod
    def empty(cls, cap: int) -> "Selection":
        return cls(np.zeros(cap, dtype=np.int64), np.zeros((cap, 6)), np.zeros(cap))


TRACK_PARAMS = np.dtype([              # track_step's parameters: one record (kernels.pack_record)
    ("cluster_radius_m", np.float64),      # returns closer than this chain into one cluster (single linkage)
    ("centroid_offset_m", np.float64),     # cluster centroid pushed back along the line of sight by this
    ("gate_m", np.float64),                # association gate (distance to the predicted position)
    ("confirm_hits", np.int64),            # measurements until a track is reported
    ("confirm_vel_var", np.float64),       # ... and its velocity variance (each axis) at most this, (m/s)^2
    ("timeout_s", np.float64),             # confirmed track deleted after this long unseen
    ("tentative_timeout_s", np.float64),   # tentative track deleted after this long unseen
    ("merge_m", np.float64),               # of two tracks closer than this the lower-ranked goes
    ("range_m", np.float64),               # only tracks within this of the own position are reported
    ("p0_pos_var", np.float64),            # new track's position variance, m^2
    ("p0_vel_var", np.float64),            # new track's velocity variance, (m/s)^2
])


@njit(cache=True)
def _measurements(pts, own, prm):
    """Robot-centre measurements (c, 3), absolute: the finite returns clustered
    (kernels.scan_centres), pushed back along the line of sight, plus the own position."""
    k = 0
    for i in range(pts.shape[0]):
        if math.isfinite(pts[i, 0]) and math.isfinite(pts[i, 1]) and math.isfinite(pts[i, 2]):
            k += 1
    if k == 0:
        return np.zeros((0, 3))
    if k < pts.shape[0]:                     # drop corrupt returns
        good = np.empty((k, 3))
        j = 0
        for i in range(pts.shape[0]):
            if math.isfinite(pts[i, 0]) and math.isfinite(pts[i, 1]) and math.isfinite(pts[i, 2]):
                good[j] = pts[i]
                j += 1
        pts = good
    z = scan_centres(pts, prm.cluster_radius_m, prm.centroid_offset_m)
    for c in range(z.shape[0]):
        for a in range(3):
            z[c, a] += own[a]
    return z


@njit(cache=True)
def _better(a, b, tab):
    """Track a ranks before track b: confirmed first, then older, then smaller id (the merge rule)."""
    if tab.confirmed[a] != tab.confirmed[b]:
        return tab.confirmed[a]
    if tab.born_t_s[a] != tab.born_t_s[b]:
        return tab.born_t_s[a] < tab.born_t_s[b]
    return tab.track_id[a] < tab.track_id[b]


@njit(cache=True)
def _compact(keep, n, tab):
    """Move the kept rows (in order) to the front; returns the new row count."""
    m = 0
    for r in range(n):
        if keep[r]:
            if m != r:
                tab.track_id[m] = tab.track_id[r]
                tab.born_t_s[m] = tab.born_t_s[r]
                tab.last_t_s[m] = tab.last_t_s[r]
                tab.hits[m] = tab.hits[r]
                tab.confirmed[m] = tab.confirmed[r]
                tab.x[m] = tab.x[r]
                tab.P[m] = tab.P[r]
            m += 1
    return m


@njit(cache=True)
def _prune(n, tab, t_s, prm):
    """Tracks unseen for their timeout go; of two tracks closer than the merge distance the one
    ranked lower (`_better`) goes, pairs taken in order of their better member's rank."""
    if n == 0:
        return 0
    keep = np.empty(n, dtype=np.bool_)
    all_alive = True
    for r in range(n):
        limit = prm.timeout_s if tab.confirmed[r] else prm.tentative_timeout_s
        keep[r] = t_s - tab.last_t_s[r] <= limit
        all_alive = all_alive and keep[r]
    if not all_alive:
        n = _compact(keep, n, tab)
    if n < 2:
        return n
    close = close_pairs(np.ascontiguousarray(tab.x[:n, :3]), prm.merge_m)
    if close.shape[0] == 0:
        return n
    rank = np.arange(n)                      # insertion sort by _better (a total order: ids unique)
    for i in range(1, n):
        v = rank[i]
        j = i - 1
        while j >= 0 and _better(v, rank[j], tab):
            rank[j + 1] = rank[j]
            j -= 1
        rank[j + 1] = v
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        order[rank[i]] = i
    key = np.empty(close.shape[0], dtype=np.int64)
    for e in range(close.shape[0]):
        key[e] = min(order[close[e, 0]], order[close[e, 1]])
    drop = np.zeros(n, dtype=np.bool_)
    for e in np.argsort(key, kind="mergesort"):
        a, b = close[e, 0], close[e, 1]
        if drop[a] or drop[b]:
            continue
        drop[a if order[a] > order[b] else b] = True
    return _compact(~drop, n, tab)


@njit(cache=True)
def _velocity_known(P, max_var):
    """The filter's velocity variance is at most max_var on every axis."""
    return P[3, 3] <= max_var and P[4, 4] <= max_var and P[5, 5] <= max_var


@njit(cache=True)
def _finish(tab, n, next_id, z, rows, cols, dist, t_s, t_age_s, own, prm, R, sel):
    """Apply an assignment (rows[j] <- z[cols[j]] within the gate: Kalman update, one more hit, seen
    now, confirmed at confirm_hits once the velocity variance is at most confirm_vel_var), start
    tentative tracks on the unused measurements, prune, and write the confirmed tracks within range
    of own into sel (row order = track-id order; age against t_age_s). Returns (n, next_id, k = number selected)."""
    used = np.zeros(z.shape[0], dtype=np.bool_)
    ws = np.empty(UPDATE_WS)
    for j in range(rows.shape[0]):
        if dist[j] <= prm.gate_m:
            r = rows[j]
            _update_row(tab.x[r], tab.P[r], z[cols[j]], R, np.inf, ws)
            tab.hits[r] += 1
            tab.last_t_s[r] = t_s
            if tab.hits[r] >= prm.confirm_hits and _velocity_known(tab.P[r], prm.confirm_vel_var):
                tab.confirmed[r] = True
            used[cols[j]] = True
    for c in range(z.shape[0]):
        if not used[c]:
            tab.track_id[n] = next_id
            next_id += 1
            for a in range(3):
                tab.x[n, a] = z[c, a]
                tab.x[n, 3 + a] = 0.0
            tab.P[n] = 0.0
            for a in range(3):
                tab.P[n, a, a] = prm.p0_pos_var
                tab.P[n, 3 + a, 3 + a] = prm.p0_vel_var
            tab.born_t_s[n] = t_s
            tab.last_t_s[n] = t_s
            tab.hits[n] = 1
            tab.confirmed[n] = prm.confirm_hits <= 1 and _velocity_known(tab.P[n], prm.confirm_vel_var)
            n += 1
    n = _prune(n, tab, t_s, prm)
    r2 = prm.range_m * prm.range_m
    k = 0
    for r in range(n):
        d0, d1, d2 = tab.x[r, 0] - own[0], tab.x[r, 1] - own[1], tab.x[r, 2] - own[2]
        if tab.confirmed[r] and d0 * d0 + d1 * d1 + d2 * d2 <= r2:
            for a in range(6):
                sel.x[k, a] = tab.x[r, a]
            sel.age_s[k] = t_age_s - tab.last_t_s[r]
            sel.track_id[k] = tab.track_id[r]
            k += 1
    return n, next_id, k


@njit(cache=True)
def _step(tab, n, next_id, predict, F, Q, pts, own_in, own, t_s, t_age_s, prm, R, z_out, sel):
    """One tracker update (track_step's body). predict False: no prediction with F, Q (first call, time not
    advancing or no tracks); pts (k, 3) the scan's returns (none: coast). own_in is this update's
    own position: when it is finite it is copied into own (the last good one), else the scan
    cannot be placed and is ignored. tab and sel need room for n + len(pts) rows, z_out for
    len(pts). Returns (status, n, next_id, k): status DONE with track_finish's results, or
    NEEDS_ASSIGNMENT (predicted, nothing else changed) with k measurements in z_out[:k] for the
    caller's assignment solver."""
    empty_i = np.zeros(0, dtype=np.int64)
    if predict:
        cv_predict(tab.x[:n], tab.P[:n], F, Q)
    z = np.zeros((0, 3))
    if math.isfinite(own_in[0] + own_in[1] + own_in[2]):
        own[:] = own_in
        if pts.shape[0]:
            z = _measurements(pts, own, prm)
    if n > 0 and z.shape[0] > 0:
        rows, cols, dist, simple = nearest_assignment(tab.x[:n], z)
        if not simple:
            z_out[:z.shape[0]] = z
            return NEEDS_ASSIGNMENT, n, next_id, z.shape[0]
    else:
        rows, cols, dist = empty_i, empty_i, np.zeros(0)
    n, next_id, k = _finish(tab, n, next_id, z, rows, cols, dist, t_s, t_age_s, own, prm, R, sel)
    return DONE, n, next_id, k


# The entry points take the TrackTable's and Selection's columns one by one (Python passes
# *table, *selection) and the parameters as a TRACK_PARAMS record: arrays cross numba's dispatcher
# in ~0.1 us each, a NamedTuple of arrays in ~4 us. Inside, the kernels use the named types.

@njit(cache=True)
def track_step(track_id, x, P, born_t_s, last_t_s, hits, confirmed, n, next_id, predict, F, Q, pts, own_in, own,
               t_s, t_age_s, params, R, z_out, sel_track_id, sel_x, sel_age_s):
    """See _step: one tracker update on TrackTable(track_id ... confirmed) with Selection(sel_*)."""
    return _step(TrackTable(track_id, x, P, born_t_s, last_t_s, hits, confirmed), n, next_id, predict, F, Q, pts,
                 own_in, own, t_s, t_age_s, params[0], R, z_out, Selection(sel_track_id, sel_x, sel_age_s))


@njit(cache=True)
def track_finish(track_id, x, P, born_t_s, last_t_s, hits, confirmed, n, next_id, z, rows, cols, dist, t_s, t_age_s,
                 own, params, R, sel_track_id, sel_x, sel_age_s):
    """See _finish: the update after the caller's assignment (rows[j] <- z[cols[j]])."""
    return _finish(TrackTable(track_id, x, P, born_t_s, last_t_s, hits, confirmed), n, next_id, z, rows, cols, dist,
                   t_s, t_age_s, own, params[0], R, Selection(sel_track_id, sel_x, sel_age_s))
