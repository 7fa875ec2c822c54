"""Compiled (numba) inner loops of the neighbour tracker: per scan they replace a few dozen small
numpy calls, whose fixed overhead - not arithmetic - dominated the tracker's cost.

- `cluster_labels`: connected components of the KD-tree pair graph (union-find; every union keeps
  the smaller root, so a component's label order is that of its smallest point index: the same
  labels as `np.unique` of min-label propagation / scipy's csgraph partition).
- `cluster_sums`: per-cluster coordinate sums and counts, summed in point order (as np.bincount).
- `cv_update_rows`: filterpy.kalman.KalmanFilter.update for a position measurement (H = [I 0]),
  row by row: S = P H' + R, K = P H' S^-1, x += K (z - H x), Joseph form
  P = (I - K H) P (I - K H)' + K R K'. tests/test_perception.py checks it against filterpy.
- `close_pairs`: pairs of rows closer than a radius, by brute force (used for a few tracks only;
  many tracks go through cKDTree).
All deterministic (no fastmath, no parallel); compiled once and cached next to this file.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def cluster_labels(k, pairs):
    """(labels (k,) int64 in 0..n-1, n) of k nodes joined by pairs (m, 2)."""
    parent = np.arange(k)
    for e in range(pairs.shape[0]):
        a = _find(parent, pairs[e, 0])
        b = _find(parent, pairs[e, 1])
        if a < b:
            parent[b] = a
        elif b < a:
            parent[a] = b
    labels = np.empty(k, dtype=np.int64)
    root_label = np.full(k, -1, dtype=np.int64)
    n = 0
    for i in range(k):
        r = _find(parent, i)
        if root_label[r] < 0:
            root_label[r] = n
            n += 1
        labels[i] = root_label[r]
    return labels, n


@njit(cache=True)
def cluster_sums(points, labels, n):
    """(sums (n, 3), counts (n,)) of the points per label, accumulated in point order."""
    sums = np.zeros((n, 3))
    counts = np.zeros(n)
    for i in range(points.shape[0]):
        c = labels[i]
        sums[c, 0] += points[i, 0]
        sums[c, 1] += points[i, 1]
        sums[c, 2] += points[i, 2]
        counts[c] += 1.0
    return sums, counts


@njit(cache=True)
def cv_update_rows(x, P, rows, z, R):
    """In place: position measurement z[j] (R (3, 3)) into state x[rows[j]] (6,), P[rows[j]] (6, 6)."""
    S = np.empty((3, 3))
    K = np.empty((6, 3))
    A = np.empty((6, 6))       # I - K H
    AP = np.empty((6, 6))
    KR = np.empty((6, 3))
    for j in range(rows.shape[0]):
        r = rows[j]
        p = P[r]
        for a in range(3):
            for b in range(3):
                S[a, b] = p[a, b] + R[a, b]
        si = np.linalg.inv(S)
        for a in range(6):                 # K = P H' S^-1 (P H' = P[:, :3])
            for b in range(3):
                acc = 0.0
                for c in range(3):
                    acc += p[a, c] * si[c, b]
                K[a, b] = acc
        y0 = z[j, 0] - x[r, 0]
        y1 = z[j, 1] - x[r, 1]
        y2 = z[j, 2] - x[r, 2]
        for a in range(6):
            x[r, a] += K[a, 0] * y0 + K[a, 1] * y1 + K[a, 2] * y2
        for a in range(6):
            for b in range(6):
                A[a, b] = (1.0 if a == b else 0.0) - (K[a, b] if b < 3 else 0.0)
        for a in range(6):
            for b in range(6):
                acc = 0.0
                for c in range(6):
                    acc += A[a, c] * p[c, b]
                AP[a, b] = acc
        for a in range(6):
            for b in range(3):
                acc = 0.0
                for c in range(3):
                    acc += K[a, c] * R[c, b]
                KR[a, b] = acc
        for a in range(6):
            for b in range(6):
                acc = 0.0
                for c in range(6):
                    acc += AP[a, c] * A[b, c]
                acc2 = 0.0
                for c in range(3):
                    acc2 += KR[a, c] * K[b, c]
                p[a, b] = acc + acc2


@njit(cache=True)
def close_pairs(pos, radius):
    """(m, 2) int64 pairs i < j with |pos[i] - pos[j]| <= radius (brute force: for few rows)."""
    n = pos.shape[0]
    r2 = radius * radius
    out = np.empty((n * (n - 1) // 2, 2), dtype=np.int64)
    m = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = pos[i, 0] - pos[j, 0]
            dy = pos[i, 1] - pos[j, 1]
            dz = pos[i, 2] - pos[j, 2]
            if dx * dx + dy * dy + dz * dz <= r2:
                out[m, 0] = i
                out[m, 1] = j
                m += 1
    return out[:m]
