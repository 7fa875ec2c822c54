"""One compiled neighbour-tracker update per scan (numba): predict, clustering, association,
Kalman updates, new tracks, track aging, duplicate merge and the range selection in one call.

Per robot per frame the tracker used to make about a dozen small kernel and numpy calls (their
fixed dispatch cost, not arithmetic, was the bulk); `track_step` does the same steps with the
same equations in the same order as `NeighbourTracker`'s Python path (tests/test_perception_compiled.py
checks them equal bit for bit on random scan sequences). The track table lives in preallocated
buffers (row = track, rows 0..n-1 in use) that the kernel updates in place.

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

import numpy as np
from numba import njit

from flightstack.perception import kernels as _helpers
from flightstack.perception.kernels import UPDATE_WS, _update_row, close_pairs, cv_predict, nearest_assignment, scan_centres
from protocol.jit_cache import refresh_if_stale

refresh_if_stale(__file__, _helpers.__file__)

DONE, NEEDS_ASSIGNMENT = 0, 1
# cfg vector layout (NeighbourTracker._cfg(), rebuilt when a parameter changes)
CLUSTER_RADIUS, CENTROID_OFFSET, GATE, CONFIRM_HITS, TIMEOUT, TENTATIVE_TIMEOUT, MERGE, RANGE, P0_POS, P0_VEL = range(10)


@njit(cache=True)
def _measurements(pts, own, cfg):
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
    z = scan_centres(pts, cfg[CLUSTER_RADIUS], cfg[CENTROID_OFFSET])
    for c in range(z.shape[0]):
        for a in range(3):
            z[c, a] += own[a]
    return z


@njit(cache=True)
def _better(a, b, ids, born, conf):
    """Track a ranks before track b: confirmed first, then older, then smaller id (the merge rule)."""
    if conf[a] != conf[b]:
        return conf[a]
    if born[a] != born[b]:
        return born[a] < born[b]
    return ids[a] < ids[b]


@njit(cache=True)
def _compact(keep, n, ids, x, P, born, last, hits, conf):
    """Move the kept rows (in order) to the front; returns the new row count."""
    m = 0
    for r in range(n):
        if keep[r]:
            if m != r:
                ids[m], born[m], last[m], hits[m], conf[m] = ids[r], born[r], last[r], hits[r], conf[r]
                x[m] = x[r]
                P[m] = P[r]
            m += 1
    return m


@njit(cache=True)
def _prune(n, ids, x, P, born, last, hits, conf, t_s, cfg):
    """Tracks unseen for their timeout go; of two tracks closer than the merge distance the one
    ranked lower (`_better`) goes, pairs taken in order of their better member's rank."""
    if n == 0:
        return 0
    keep = np.empty(n, dtype=np.bool_)
    all_alive = True
    for r in range(n):
        limit = cfg[TIMEOUT] if conf[r] else cfg[TENTATIVE_TIMEOUT]
        keep[r] = t_s - last[r] <= limit
        all_alive = all_alive and keep[r]
    if not all_alive:
        n = _compact(keep, n, ids, x, P, born, last, hits, conf)
    if n < 2:
        return n
    close = close_pairs(np.ascontiguousarray(x[:n, :3]), cfg[MERGE])
    if close.shape[0] == 0:
        return n
    rank = np.arange(n)                      # insertion sort by _better (a total order: ids unique)
    for i in range(1, n):
        v = rank[i]
        j = i - 1
        while j >= 0 and _better(v, rank[j], ids, born, conf):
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
    return _compact(~drop, n, ids, x, P, born, last, hits, conf)


@njit(cache=True)
def track_finish(ids, x, P, born, last, hits, conf, n, next_id, z, rows, cols, dist, t_s, t_age_s, own, cfg, R,
                 sel_ids):
    """Apply an assignment (rows[j] <- z[cols[j]] within the gate: Kalman update, one more hit, seen
    now, confirmed at CONFIRM_HITS), start tentative tracks on the unused measurements, prune, and
    select the confirmed tracks within range of own. Returns (n, next_id, sel (k, 7) = [x, age_s])
    with the selected ids in sel_ids[:k], the selection in row order (= track-id order)."""
    used = np.zeros(z.shape[0], dtype=np.bool_)
    ws = np.empty(UPDATE_WS)
    for j in range(rows.shape[0]):
        if dist[j] <= cfg[GATE]:
            r = rows[j]
            _update_row(x[r], P[r], z[cols[j]], R, np.inf, ws)
            hits[r] += 1
            last[r] = t_s
            if hits[r] >= cfg[CONFIRM_HITS]:
                conf[r] = True
            used[cols[j]] = True
    for c in range(z.shape[0]):
        if not used[c]:
            ids[n] = next_id
            next_id += 1
            for a in range(3):
                x[n, a] = z[c, a]
                x[n, 3 + a] = 0.0
            P[n] = 0.0
            for a in range(3):
                P[n, a, a] = cfg[P0_POS]
                P[n, 3 + a, 3 + a] = cfg[P0_VEL]
            born[n] = t_s
            last[n] = t_s
            hits[n] = 1
            conf[n] = cfg[CONFIRM_HITS] <= 1
            n += 1
    n = _prune(n, ids, x, P, born, last, hits, conf, t_s, cfg)
    r2 = cfg[RANGE] * cfg[RANGE]
    k = 0
    ok = np.zeros(n, dtype=np.bool_)
    for r in range(n):
        d0, d1, d2 = x[r, 0] - own[0], x[r, 1] - own[1], x[r, 2] - own[2]
        if conf[r] and d0 * d0 + d1 * d1 + d2 * d2 <= r2:
            ok[r] = True
            k += 1
    sel = np.empty((k, 7))
    j = 0
    for r in range(n):
        if ok[r]:
            for a in range(6):
                sel[j, a] = x[r, a]
            sel[j, 6] = t_age_s - last[r]
            sel_ids[j] = ids[r]
            j += 1
    return n, next_id, sel


@njit(cache=True)
def track_step(ids, x, P, born, last, hits, conf, n, next_id, predict, F, Q, pts, own_in, own, t_s, t_age_s,
               cfg, R, z_out, sel_ids):
    """One tracker update. predict False: no prediction with F, Q (first call, time not
    advancing or no tracks); pts (k, 3) the scan's returns (none: coast). own_in is this update's own position: when it is finite
    it is copied into own (the last good one), else the scan cannot be placed and is ignored.
    Buffers need room for n + len(pts) rows (table, sel_ids) and len(pts) rows (z_out). Returns
    (status, n, next_id, sel, c): status DONE with track_finish's results (c = len(sel)), or
    NEEDS_ASSIGNMENT (predicted, nothing else changed) with the c measurements in z_out[:c] for
    the caller's assignment solver. (Few returned arrays: each costs a boxing per call.)"""
    empty_i = np.zeros(0, dtype=np.int64)
    if predict:
        cv_predict(x[:n], P[:n], F, Q)
    z = np.zeros((0, 3))
    if math.isfinite(own_in[0] + own_in[1] + own_in[2]):
        own[:] = own_in
        if pts.shape[0]:
            z = _measurements(pts, own, cfg)
    if n > 0 and z.shape[0] > 0:
        rows, cols, dist, simple = nearest_assignment(x[:n], z)
        if not simple:
            z_out[:z.shape[0]] = z
            return NEEDS_ASSIGNMENT, n, next_id, np.zeros((0, 7)), z.shape[0]
    else:
        rows, cols, dist = empty_i, empty_i, np.zeros(0)
    n, next_id, sel = track_finish(ids, x, P, born, last, hits, conf, n, next_id, z, rows, cols, dist,
                                   t_s, t_age_s, own, cfg, R, sel_ids)
    return DONE, n, next_id, sel, sel.shape[0]
