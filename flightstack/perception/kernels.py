"""Compiled (numba) inner loops of the trackers: per scan they replace a few dozen small numpy
calls, whose fixed overhead - not arithmetic - dominated the trackers' cost.

- `cluster_labels`: connected components of the close-pair graph (union-find; every union keeps
  the smaller root, so a component's label order is that of its smallest point index).
- `cluster_sums`: per-cluster coordinate sums and counts, summed in point order.
- `_update_row` / `cv_gated_update`: the Kalman update for a position measurement (H = [I 0]):
  S = P H' + R, K = P H' S^-1, x += K (z - H x), Joseph form P = (I - K H) P (I - K H)' + K R K'
  (the gated one first rejects y' S^-1 y > gate); `cv_predict`: x = F x, P = F P F' + Q, with
  F, Q from `cv_model` (constant velocity, white-noise acceleration).
- `close_pairs`: pairs of points closer than a radius, by sort and sweep along x.
- `payload_step`: the payload tracker's per-frame predict + camera update (`PAYLOAD_PARAMS`).
All deterministic (no fastmath, no parallel); compiled once and cached next to this file.
track_kernels.py compiles several of these into its own cache; numba does not invalidate it when
this file changes, so track_kernels.py calls protocol.jit_cache.refresh_if_stale at import.
"""
from __future__ import annotations

import numpy as np
from numba import njit


def cv_model(dt_s: float, accel_var: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity transition F and the discrete white-noise acceleration process noise Q
    for state [x, y, z, vx, vy, vz]: per axis var * [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] (cached:
    the control loop's dt repeats)."""
    key = (round(dt_s, 9), accel_var)
    hit = _CV_CACHE.get(key)
    if hit is None:
        f = np.eye(6)
        f[:3, 3:] = np.eye(3) * dt_s
        q = np.kron(np.array([[.25 * dt_s ** 4, .5 * dt_s ** 3], [.5 * dt_s ** 3, dt_s ** 2]]), np.eye(3)) * accel_var
        hit = _CV_CACHE[key] = (f, q)
        if len(_CV_CACHE) > 64:
            _CV_CACHE.pop(next(iter(_CV_CACHE)))
    return hit


_CV_CACHE: dict = {}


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
def _inv3(S, out):
    """Inverse of a 3x3 matrix by cofactors into out (S is an innovation covariance: symmetric,
    positive definite, well conditioned; agrees with LAPACK's inverse, which filterpy uses, to ~1e-15)."""
    c00 = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
    c01 = S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]
    c02 = S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]
    det = S[0, 0] * c00 + S[0, 1] * c01 + S[0, 2] * c02
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]) / det
    out[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) / det
    out[2, 1] = (S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]) / det
    out[0, 2] = (S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]) / det
    out[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) / det
    out[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) / det
    return out


UPDATE_WS = 129      # scratch floats of one _update_row


@njit(cache=True)
def _update_row(x, p, z, R, gate_chi2, ws):
    """One position measurement into x (6,), p (6, 6) in place, unless its normalised innovation
    y' S^-1 y exceeds gate_chi2. Returns that chi-square value. ws: UPDATE_WS scratch floats
    (the temporaries live there: one allocation per kernel call, not seven per update)."""
    S = ws[0:9].reshape((3, 3))
    si = ws[9:18].reshape((3, 3))
    y = ws[18:21]
    K = ws[21:39].reshape((6, 3))
    A = ws[39:75].reshape((6, 6))
    AP = ws[75:111].reshape((6, 6))
    KR = ws[111:129].reshape((6, 3))
    for a in range(3):
        for b in range(3):
            S[a, b] = p[a, b] + R[a, b]
    _inv3(S, si)
    for a in range(3):
        y[a] = z[a] - x[a]
    chi2 = 0.0
    for a in range(3):
        for b in range(3):
            chi2 += y[a] * si[a, b] * y[b]
    if chi2 > gate_chi2:
        return chi2
    # K = P H' S^-1 (P H' = P[:, :3])
    for a in range(6):
        for b in range(3):
            acc = 0.0
            for c in range(3):
                acc += p[a, c] * si[c, b]
            K[a, b] = acc
    for a in range(6):
        x[a] += K[a, 0] * y[0] + K[a, 1] * y[1] + K[a, 2] * y[2]
    # A = I - K H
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
    for a in range(6):                     # Joseph form (I - K H) P (I - K H)' + K R K'
        for b in range(6):
            acc = 0.0
            for c in range(6):
                acc += AP[a, c] * A[b, c]
            acc2 = 0.0
            for c in range(3):
                acc2 += KR[a, c] * K[b, c]
            p[a, b] = acc + acc2
    return chi2


@njit(cache=True)
def cv_gated_update(x, P, z, R, gate_chi2):
    """In place: one gated position measurement into x (6,), P (6, 6); True if accepted."""
    return not (_update_row(x, P, z, R, gate_chi2, np.empty(UPDATE_WS)) > gate_chi2)


@njit(cache=True)
def close_pairs(pos, radius):
    """(m, 2) int64 pairs (i, j) with |pos[i] - pos[j]| <= radius, each pair once, by sort and
    sweep along x: after sorting, a point is compared only with the following points less than
    radius further in x (a scan's returns spread over metres, so a handful each)."""
    n = pos.shape[0]
    r2 = radius * radius
    order = np.argsort(pos[:, 0], kind="mergesort")
    cap = 4 * n + 16
    out = np.empty((cap, 2), dtype=np.int64)
    m = 0
    for a in range(n):
        i = order[a]
        for b in range(a + 1, n):
            j = order[b]
            dx = pos[j, 0] - pos[i, 0]
            if dx > radius:
                break
            dy = pos[i, 1] - pos[j, 1]
            dz = pos[i, 2] - pos[j, 2]
            if dx * dx + dy * dy + dz * dz <= r2:
                if m == cap:
                    bigger = np.empty((2 * cap, 2), dtype=np.int64)
                    bigger[:m] = out[:m]
                    out = bigger
                    cap *= 2
                out[m, 0] = min(i, j)
                out[m, 1] = max(i, j)
                m += 1
    return out[:m]


@njit(cache=True)
def nearest_assignment(tracks, z):
    """The optimal (minimum total distance) one-to-one assignment between the rows of tracks (m, >= 3)
    and z (c, 3) when it is simply everyone's nearest: if m <= c and the tracks' nearest
    measurements are all different, no other assignment can be cheaper (likewise with the roles
    swapped). Returns (rows, cols, distances) sorted by row, as scipy's linear_sum_assignment,
    or ok False when nearest choices collide (the caller then solves the assignment problem)."""
    m, c = tracks.shape[0], z.shape[0]
    d2 = np.empty((m, c))
    for i in range(m):
        for j in range(c):
            dx = tracks[i, 0] - z[j, 0]
            dy = tracks[i, 1] - z[j, 1]
            dz = tracks[i, 2] - z[j, 2]
            d2[i, j] = dx * dx + dy * dy + dz * dz
    k = min(m, c)
    rows = np.empty(k, dtype=np.int64)
    cols = np.empty(k, dtype=np.int64)
    dist = np.empty(k)
    if m <= c:
        taken = np.zeros(c, dtype=np.bool_)
        for i in range(m):
            best = 0
            for j in range(1, c):
                if d2[i, j] < d2[i, best]:
                    best = j
            if taken[best]:
                return rows, cols, dist, False
            taken[best] = True
            rows[i], cols[i], dist[i] = i, best, np.sqrt(d2[i, best])
    else:
        owner = np.full(m, -1, dtype=np.int64)
        for j in range(c):
            best = 0
            for i in range(1, m):
                if d2[i, j] < d2[best, j]:
                    best = i
            if owner[best] >= 0:
                return rows, cols, dist, False
            owner[best] = j
        n = 0
        for i in range(m):
            if owner[i] >= 0:
                rows[n], cols[n], dist[n] = i, owner[i], np.sqrt(d2[i, owner[i]])
                n += 1
    return rows, cols, dist, True


@njit(cache=True)
def cv_predict(x, P, F, Q):
    """In place, every row: x = F x, P = F P F' + Q (filterpy's KalmanFilter.predict)."""
    xn = np.empty(6)
    FP = np.empty((6, 6))
    for r in range(x.shape[0]):
        for a in range(6):
            acc = 0.0
            for c in range(6):
                acc += F[a, c] * x[r, c]
            xn[a] = acc
        x[r, :] = xn
        p = P[r]
        for a in range(6):
            for b in range(6):
                acc = 0.0
                for c in range(6):
                    acc += F[a, c] * p[c, b]
                FP[a, b] = acc
        for a in range(6):
            for b in range(6):
                acc = 0.0
                for c in range(6):
                    acc += FP[a, c] * F[b, c]
                p[a, b] = acc + Q[a, b]


@njit(cache=True)
def camera_measurement(own, bearing, distance, distance_frac, bearing_sigma_rad, min_sigma):
    """Payload camera detection -> (z (3,), R (3, 3)): z = own + b d (b = bearing normalised),
    R = s_par^2 b b' + s_perp^2 (I - b b'), s_par = max(frac d, min), s_perp = max(sigma d, min)."""
    nb = np.sqrt(bearing[0] * bearing[0] + bearing[1] * bearing[1] + bearing[2] * bearing[2])
    b = bearing / nb
    s_par = max(distance_frac * distance, min_sigma)
    s_perp = max(bearing_sigma_rad * distance, min_sigma)
    z = own + b * distance
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            bb = b[i] * b[j]
            R[i, j] = s_par * s_par * bb + s_perp * s_perp * ((1.0 if i == j else 0.0) - bb)
    return z, R


@njit(cache=True)
def scan_centres(points, radius, centroid_offset):
    """close_pairs -> cluster_labels -> cluster_sums in one call, then each centroid pushed back
    along its line of sight: c (1 + offset / max(|c|, 1e-6)). Returns (n, 3)."""
    k = points.shape[0]
    labels, n = cluster_labels(k, close_pairs(points, radius))
    cen, counts = cluster_sums(points, labels, n)
    for c in range(n):
        for a in range(3):
            cen[c, a] /= counts[c]
        d = np.sqrt(cen[c, 0] * cen[c, 0] + cen[c, 1] * cen[c, 1] + cen[c, 2] * cen[c, 2])
        s = 1.0 + centroid_offset / max(d, 1e-6)
        for a in range(3):
            cen[c, a] *= s
    return cen


# payload_step results (what the camera detection did to the payload filter)
PAYLOAD_NONE, PAYLOAD_INIT, PAYLOAD_ACCEPTED, PAYLOAD_REJECTED, PAYLOAD_REINIT = range(5)


def pack_record(dtype: np.dtype, **fields) -> np.ndarray:
    """A one-element array of record dtype `dtype` with every field given by name (a kernel
    reads it as params[0].field; a record array crosses numba's dispatcher far faster than a
    NamedTuple)."""
    if set(fields) != set(dtype.names):
        raise ValueError(f"fields {sorted(fields)} != {sorted(dtype.names)}")
    rec = np.zeros(1, dtype=dtype)
    for name, value in fields.items():
        rec[name] = value
    return rec


PAYLOAD_PARAMS = np.dtype([
    ("distance_frac", np.float64),          # camera depth sigma = distance_frac * distance
    ("bearing_sigma_rad", np.float64),      # camera sigma across the bearing = bearing_sigma_rad * distance
    ("min_sigma_m", np.float64),            # floor of both
    ("timeout_s", np.float64),              # no accepted detection for this long: re-initialise on the next
    ("gate_chi2", np.float64),              # chi-square gate (3 dof) of the camera update
    ("reinit_after_rejects", np.int64),     # this many gate rejections in a row: re-initialise on the latest
    ("init_vel_var", np.float64),           # velocity variance of a new track, (m/s)^2
])


@njit(cache=True)
def _payload_init(x, p, z, R, init_vel_var):
    """Filter state on a measurement: x = [z, 0], P = diag(R, init_vel_var I)."""
    for a in range(6):
        x[a] = z[a] if a < 3 else 0.0
        for b in range(6):
            p[a, b] = 0.0
    for a in range(3):
        for b in range(3):
            p[a, b] = R[a, b]
        p[3 + a, 3 + a] = init_vel_var


@njit(cache=True)
def payload_step(x, P, has_track, predict, F, Q, own, detected, bearing, distance, t_s, last_camera_t_s,
                 rejects_in_row, params):
    """PayloadTracker's per-frame work in one call: predict x (6,), P (6, 6) with F, Q (if
    predict), then fold in the camera detection when it is valid (own position finite, distance
    finite > 0, |bearing|^2 finite > 0.25): (re-)initialise when there is no track or the last
    accepted one is older than the timeout, else the chi-square-gated update, re-initialising
    after the rejects in a row reach their limit. params: one PAYLOAD_PARAMS record. Returns
    PAYLOAD_NONE / _INIT / _ACCEPTED / _REJECTED / _REINIT."""
    prm = params[0]
    if predict:
        cv_predict(x.reshape((1, 6)), P.reshape((1, 6, 6)), F, Q)
    if not detected or not np.isfinite(own[0] + own[1] + own[2]):
        return PAYLOAD_NONE
    if not (np.isfinite(distance) and distance > 0):
        return PAYLOAD_NONE
    bb = bearing[0] * bearing[0] + bearing[1] * bearing[1] + bearing[2] * bearing[2]
    if not (np.isfinite(bb) and bb > 0.25):
        return PAYLOAD_NONE
    z, R = camera_measurement(own, bearing, distance, prm.distance_frac, prm.bearing_sigma_rad, prm.min_sigma_m)
    if not has_track or t_s - last_camera_t_s > prm.timeout_s:
        _payload_init(x, P, z, R, prm.init_vel_var)
        return PAYLOAD_INIT
    if not (_update_row(x, P, z, R, prm.gate_chi2, np.empty(UPDATE_WS)) > prm.gate_chi2):
        return PAYLOAD_ACCEPTED
    if rejects_in_row + 1 >= prm.reinit_after_rejects:
        _payload_init(x, P, z, R, prm.init_vel_var)
        return PAYLOAD_REINIT
    return PAYLOAD_REJECTED
