"""The neighbour tracker's one-call compiled update (backend "batched") against its stepwise
Python path (backend "stepwise"): bit-identical tracks and outputs on sequences that exercise
every branch (new tracks, confirmation, timeouts, duplicate merges, the assignment fallback,
corrupt returns, a lost own position, a clock that stalls or steps back)."""
import numpy as np
import pytest

import flightstack.perception.neighbours as neighbours_mod
from protocol.messages import LidarScan
from flightstack.perception.neighbours import NeighbourTracker


def scans(seed: int, steps: int = 400):
    """(scan or None, own position, t_s) per step: 5 neighbours, two of them crossing 0.15 m apart
    (their clusters merge, their tracks collide), spurious single returns, NaN returns, dropped
    scans, a NaN own position, repeated and backward time stamps."""
    rng = np.random.default_rng(seed)
    t = 0.0
    for k in range(steps):
        t += 0.02 if k % 97 else -0.01           # a clock that steps back now and then
        if k % 131 == 5:
            t -= 0.02                            # ... or repeats a stamp
        own = np.array([0.1 * np.sin(t), 0.0, 10.0]) + rng.normal(0, 0.01, 3)
        tgt = np.array([[3.0, 0.0, 10.0], [-2.0 + 0.8 * t, 2.0, 10.0], [2.0 - 0.8 * t, 2.15, 10.0],
                        [0.0, -4.0 + 0.2 * np.cos(3 * t), 10.5], [6.0, 6.0, 10.0]])
        pts = []
        for j, p in enumerate(tgt):
            if rng.random() < 0.1 or (j == 4 and 3.0 < t < 4.0):      # dropout; robot 5 away for 1 s
                continue
            pts.append(p - own + rng.normal(0, 0.05, (6, 3)))
        if rng.random() < 0.2:
            pts.append(rng.uniform(-5, 5, (1, 3)))                      # spurious return
        pts = np.concatenate(pts) if pts else np.zeros((0, 3))
        if rng.random() < 0.03:
            pts[0, int(rng.integers(0, 3))] = np.nan if rng.random() < 0.5 else np.inf
        if rng.random() < 0.02:
            own = own.copy()
            own[1] = np.nan
        if rng.random() < 0.05:
            yield None, own, t
        else:
            yield LidarScan(t, pts), own, t


@pytest.mark.parametrize("seed, sweep_max", [(1, 2048), (2, 2048), (3, 2048), (4, 24)])
def test_compiled_update_equals_stepwise_bit_for_bit(seed, sweep_max, monkeypatch):
    """sweep_max 24: scans above 24 points take the stepwise path in the batched tracker too, so
    it switches between its two paths on one track table."""
    monkeypatch.setattr(neighbours_mod, "SWEEP_MAX_POINTS", sweep_max)
    calls = []
    lsa = neighbours_mod.linear_sum_assignment
    monkeypatch.setattr(neighbours_mod, "linear_sum_assignment", lambda c: calls.append(1) or lsa(c))
    fast = NeighbourTracker(5.0, confirm_hits=3)
    ref = NeighbourTracker(5.0, confirm_hits=3, backend="stepwise")
    shrank, max_id, seen = 0, 0, 0
    for scan, own, t in scans(seed):
        n_before = ref.n_tracks
        a = fast.update(scan, own, t_s=t)
        b = ref.update(scan, own, t_s=t)
        assert [n.track_id for n in a] == [n.track_id for n in b]
        for na, nb in zip(a, b):
            assert na.position_m.tobytes() == nb.position_m.tobytes()
            assert na.velocity_m_s.tobytes() == nb.velocity_m_s.tobytes()
            assert na.age_s == nb.age_s
        assert fast.n_tracks == ref.n_tracks
        for name in ("ids", "x", "P", "born_t_s", "last_t_s", "hits", "confirmed"):
            assert getattr(fast, name).tobytes() == getattr(ref, name).tobytes(), name
        shrank += ref.n_tracks < n_before
        seen += len(a)
        max_id = max([max_id] + [n.track_id for n in a])
    assert len(calls) >= 2                  # both paths took the assignment fallback (once each)
    assert shrank >= 3 and max_id > 5       # tracks were deleted or merged, and new ones confirmed
    assert seen > 4 * 300                   # most of the time the 4-5 neighbours are reported


def test_compiled_update_grows_its_table_and_keeps_outputs_independent():
    tr = NeighbourTracker(50.0, confirm_hits=1)
    pts = np.array([[1.0 * k, 0.0, 0.0] for k in range(1, 41)])    # 40 neighbours > initial 16 rows
    a = tr.update(LidarScan(0.0, pts), np.zeros(3))
    assert tr.n_tracks == 40 and len(a) == 40 and [n.track_id for n in a] == list(range(1, 41))
    first = a[0].position_m.copy()
    a[0].position_m[:] = 99.0                   # the caller's arrays are not the track table
    b = tr.update(LidarScan(0.02, pts), np.zeros(3))
    assert b[0].position_m == pytest.approx(first, abs=1e-3)
    assert tr.x[0, :3] == pytest.approx(first, abs=1e-3)


def test_payload_compiled_equals_stepwise_bit_for_bit():
    """Detections with misses, false detections (gate, re-init after 3), a 1.2 s outage (timeout,
    re-acquire), corrupt messages, a NaN own position: same states and counters bit for bit."""
    from protocol.messages import PayloadDetection
    from flightstack.perception.payload import PayloadTracker
    rng = np.random.default_rng(5)
    fast, ref = PayloadTracker(), PayloadTracker(backend="stepwise")
    inits = 0
    for k in range(700):
        t = k * 0.02
        rel = np.array([0.3 * np.sin(1.5 * t), 0.2 * np.cos(1.5 * t), -2.0])
        if 200 <= k < 203:
            rel = rel + [3.0, 0.0, 0.0]                                  # false detections
        d = float(np.linalg.norm(rel)) * (1 + 0.05 * rng.normal())
        b = rel / np.linalg.norm(rel) + rng.normal(0, 0.01, 3)
        det = PayloadDetection(t, True, b, d)
        if rng.random() < 0.1 or 400 <= k < 460:
            det = PayloadDetection(t, False) if rng.random() < 0.5 else None
        elif rng.random() < 0.03:
            det = PayloadDetection(t, True, np.array([np.nan, 0.0, -1.0]) if rng.random() < 0.5 else b, -1.0)
        own = np.array([0.5 * t, 0.0, 10.0]) + rng.normal(0, 0.02, 3)
        if rng.random() < 0.02:
            own[0] = np.nan
        pa, va = fast.update(det, own, t)
        pb, vb = ref.update(det, own, t)
        assert (pa is None) == (pb is None)
        if pa is not None:
            assert pa.tobytes() == pb.tobytes() and va.tobytes() == vb.tobytes()
            assert fast.P.tobytes() == ref.P.tobytes()
        inits += pa is not None and pb is not None and fast._last_camera_t_s == t
    assert fast.rejected == ref.rejected >= 3 and fast.reinits == ref.reinits >= 1
    assert fast.lost is False and inits > 400


def test_compiled_paths_see_parameters_changed_after_construction():
    """Range and gate changed on a live tracker (the stepwise path reads them live)."""
    fast = NeighbourTracker(5.0, confirm_hits=3)
    ref = NeighbourTracker(5.0, confirm_hits=3, backend="stepwise")
    dropped = 0
    for k, (scan, own, t) in enumerate(scans(7, steps=200)):
        if k == 100:
            for tr in (fast, ref):
                tr.range_m, tr.gate_m = 3.5, 0.5 * tr.gate_m
        a, b = fast.update(scan, own, t_s=t), ref.update(scan, own, t_s=t)
        assert [n.track_id for n in a] == [n.track_id for n in b]
        assert all(na.position_m.tobytes() == nb.position_m.tobytes() for na, nb in zip(a, b))
        dropped += k > 100 and len(b) < 4
    assert dropped > 50                                  # 3.5 m hides the neighbours at 4 m and beyond
