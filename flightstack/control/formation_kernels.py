"""Compiled (numba) neighbour part of the formation baseline (baselines.FormationController):
the neighbours in range, their slot-assignment costs, the gating of the assignment and the
consensus sums, without numpy's per-call overhead on a few 3-vectors (the assignment itself is
scipy's Hungarian, baselines.assign_slots).
No fastmath, no parallel; cached next to this file."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def slot_costs(offsets, i, rel):
    """Assignment cost |o_i + rel_r - o_s| of each neighbour r (rel: (k, 3), neighbour minus own
    position) to every slot s but i. Returns (cost (k, N - 1), slot index of each column)."""
    n = offsets.shape[0]
    others = np.empty(n - 1, dtype=np.int64)
    for s in range(n - 1):
        others[s] = s if s < i else s + 1
    cost = np.empty((rel.shape[0], n - 1))
    for r in range(rel.shape[0]):
        for s in range(n - 1):
            acc = 0.0
            for c in range(3):
                e = offsets[i, c] + rel[r, c] - offsets[others[s], c]
                acc += e * e
            cost[r, s] = math.sqrt(acc)
    return cost, others


@njit(cache=True)
def candidates(xj, x, range_m, offsets, i):
    """The neighbours (positions xj (M, 3)) within range_m of x horizontally and their slot
    costs (slot_costs). Returns (rows of xj kept (k,), rel (k, 3), cost (k, N - 1), slot of
    each column)."""
    keep = np.empty(xj.shape[0], dtype=np.int64)
    k = 0
    for j in range(xj.shape[0]):
        if math.hypot(xj[j, 0] - x[0], xj[j, 1] - x[1]) <= range_m:
            keep[k] = j
            k += 1
    rel = np.empty((k, 3))
    for r in range(k):
        for c in range(3):
            rel[r, c] = xj[keep[r], c] - x[c]
    cost, others = slot_costs(offsets, i, rel)
    return keep[:k], rel, cost, others


@njit(cache=True)
def gated_slots(rows, cols, cost, others, gate_m):
    """Slots of an assignment (rows, cols) of the cost matrix's rows to its columns: row r gets
    slot others[col] if its cost is within gate_m, else -1. Returns (slots, distance to the
    matched slot (inf if unmatched))."""
    slots = np.full(cost.shape[0], -1, dtype=np.int64)
    dist = np.full(cost.shape[0], np.inf)
    for k in range(rows.shape[0]):
        r, c = rows[k], cols[k]
        dist[r] = cost[r, c]
        if cost[r, c] <= gate_m:
            slots[r] = others[c]
    return slots, dist


@njit(cache=True)
def consensus(rel, vj, keep, v, slots, d, i, k_c, c_c, w):
    """k_c sum_r w_r (rel_r - (d_s(r) - d_i)) and c_c sum_r w_r (vj[keep[r]] - v) over the
    candidates with a slot (slots[r] >= 0) and w_r > 0 (w (k,): the follow fade, ones when off).
    Returns (consensus (3,), consensus damping (3,), neighbours used)."""
    cons = np.zeros(3)
    damp = np.zeros(3)
    used = 0
    for r in range(rel.shape[0]):
        s = slots[r]
        if s < 0 or w[r] <= 0:
            continue
        used += 1
        for c in range(3):
            cons[c] += w[r] * (rel[r, c] - (d[s, c] - d[i, c]))
            damp[c] += w[r] * (vj[keep[r], c] - v[c])
    for c in range(3):
        cons[c] *= k_c
        damp[c] *= c_c
    return cons, damp, used


_WARM = []


def warm_up() -> None:
    """Compile (or load from cache) the kernels above once per process (see kernels.warm_up)."""
    if not _WARM:
        d, z3, p = np.eye(3), np.zeros(3), np.ones((1, 3))
        keep, rel, cost, others = candidates(p, z3, 8.0, d, 0)
        ix = np.zeros(1, dtype=np.int64)
        slots, _ = gated_slots(ix, ix, cost, others, 1.5)
        consensus(rel, p, keep, z3, slots, d, 0, 1.0, 1.0, np.ones(1))
        _WARM.append(True)
