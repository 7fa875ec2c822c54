"""Compiled (numba) neighbour part of the formation baseline (baselines.FormationController):
the neighbours in range, their slot-assignment costs and the consensus sums, without numpy's
per-call overhead on a few 3-vectors (the assignment itself is scipy's, baselines.assign_slots).
No fastmath, no parallel; cached next to this file."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def in_range(xj, x, range_m):
    """Rows of the neighbour positions xj (M, 3) within range_m of x horizontally."""
    keep = np.empty(xj.shape[0], dtype=np.int64)
    k = 0
    for j in range(xj.shape[0]):
        if math.hypot(xj[j, 0] - x[0], xj[j, 1] - x[1]) <= range_m:
            keep[k] = j
            k += 1
    return keep[:k]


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
def consensus(rel, vj, v, slots, d, i, k_c, c_c):
    """k_c sum_r (rel_r - (d_s(r) - d_i)) and c_c sum_r (v_r - v) over the neighbours with a slot
    (slots[r] >= 0). Returns (consensus (3,), consensus damping (3,), neighbours used)."""
    cons = np.zeros(3)
    damp = np.zeros(3)
    used = 0
    for r in range(rel.shape[0]):
        s = slots[r]
        if s < 0:
            continue
        used += 1
        for c in range(3):
            cons[c] += rel[r, c] - (d[s, c] - d[i, c])
            damp[c] += vj[r, c] - v[c]
    for c in range(3):
        cons[c] *= k_c
        damp[c] *= c_c
    return cons, damp, used


_WARM = []


def warm_up() -> None:
    """Compile (or load from cache) the kernels above once per process (see kernels.warm_up)."""
    if not _WARM:
        d, z3, p = np.eye(3), np.zeros(3), np.ones((1, 3))
        in_range(p, z3, 8.0)
        slot_costs(d, 0, p)
        consensus(p, p, z3, np.zeros(1, dtype=np.int64), d, 0, 1.0, 1.0)
        _WARM.append(True)
