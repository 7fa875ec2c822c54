"""Flight-stack perception: clustering, neighbour tracks (accuracy, identities, birth/deletion),
payload tracker under noise and missed frames, cable-force filter, the facade, fed by sim sensors."""
import math

import numpy as np
import pytest

from flightstack.control.types import Observation
from flightstack.perception import Perception
from protocol.constants import REFLECTOR_RADIUS_M
from protocol.messages import LidarScan, PayloadDetection, TensionReading
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from flightstack.perception.kernels import close_pairs, cluster_labels, scan_centres
from flightstack.perception.neighbours import NeighbourTracker
from flightstack.perception.payload import PayloadTracker
from flightstack.perception.tension import CableForceEstimator
from sim.sensors import SensorSuite
from test_sensors import mission, state

DT = 0.02


def test_clustering_splits_robots_and_corrects_centroid():
    rng = np.random.default_rng(0)
    centres = np.array([[3.0, 0.0, 0.0], [3.0, 1.0, 0.2], [-2.0, -2.0, 1.0]])
    pts = []
    for c in centres:       # points on the near half of the reflector, as the sensor makes them
        u = c / np.linalg.norm(c)
        d = rng.normal(size=(40, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        d[d @ u > 0] *= -1
        pts.append(c + REFLECTOR_RADIUS_M * d)
    pts = np.concatenate(pts)
    labels, n = cluster_labels(len(pts), close_pairs(pts, 0.4))
    assert n == 3 and len(set(labels[:40])) == 1 and labels[0] != labels[40] != labels[80]
    # Uniform on a hemisphere the mean depth is R/2: correct with that and the centres come back.
    cen = scan_centres(pts, 0.4, REFLECTOR_RADIUS_M / 2)
    err = np.min(np.linalg.norm(cen[:, None, :] - centres[None], axis=2), axis=0)
    assert err.max() < 0.03
    assert len(scan_centres(np.zeros((0, 3)), 0.4, 0.1)) == 0


def test_connected_labels_match_scipy_csgraph():
    rng = np.random.default_rng(1)
    for k, m in [(1, 0), (10, 0), (50, 40), (200, 400), (300, 150)]:
        pairs = rng.integers(0, k, (m, 2)) if m else np.zeros((0, 2), dtype=np.int64)
        labels, n = cluster_labels(k, pairs)
        g = coo_matrix((np.ones(m), (pairs[:, 0], pairs[:, 1])), shape=(k, k))
        n_ref, ref = connected_components(g, directed=False)
        assert n == n_ref
        # Same partition: a bijection between label sets.
        assert len(set(zip(labels.tolist(), ref.tolist()))) == n


def run_neighbours(n_steps, positions, suite, tracker, own_noise_m=0.02, seed=0):
    """positions(t) -> (N, 3) truth, robot 0 is the observer. Yields (t, truth, neighbours)."""
    rng = np.random.default_rng(seed)
    for k in range(n_steps):
        t = k * DT
        pos = positions(t)
        frame = suite.sample(state(pos, t_s=t))[0]
        yield t, pos, tracker.update(frame.lidar, pos[0] + rng.normal(0, own_noise_m, 3), t_s=t)


def test_tracker_converges_to_moving_neighbour():
    suite = SensorSuite(mission(2), np.random.default_rng(1))   # default noise 3 cm, 5 % dropout
    tracker = NeighbourTracker(8.0)
    vel = np.array([0.8, -0.2, 0.05])     # relative to the observer (0.5, -0.2, 0.05): stays in the FOV
    pos_err, vel_err = [], []
    for t, pos, nb in run_neighbours(400, lambda t: np.array([[0.3 * t, 0, 10], [-2.0, 2.0, 10.0] + vel * t]),
                                     suite, tracker):
        if t > 2.0:
            assert len(nb) == 1 and nb[0].track_id == 1
            pos_err.append(np.linalg.norm(nb[0].position_m - pos[1]))
            vel_err.append(np.linalg.norm(nb[0].velocity_m_s - vel))
    pos_err, vel_err = np.array(pos_err), np.array(vel_err)
    assert np.sqrt(np.mean(pos_err ** 2)) < 0.05 and np.percentile(pos_err, 95) < 0.1
    assert np.sqrt(np.mean(vel_err ** 2)) < 0.1


def test_two_crossing_neighbours_keep_their_identities():
    suite = SensorSuite(mission(3), np.random.default_rng(2))
    tracker = NeighbourTracker(8.0)

    def positions(t):   # pass each other 1.0 m apart at t = 3 s, 2 m/s relative speed
        return np.array([[0, 0, 10], [-3.0 + t, 2.0, 10.0], [3.0 - t, 3.0, 10.0]])

    ids = None
    for t, pos, nb in run_neighbours(300, positions, suite, tracker):
        if t < 0.5:
            continue
        assert len(nb) == 2
        owner = [int(np.argmin(np.linalg.norm(pos[1:] - n.position_m, axis=1))) + 1 for n in nb]
        now = dict(zip(owner, [n.track_id for n in nb]))
        ids = ids or now
        assert now == ids, t
        assert max(np.linalg.norm(n.position_m - pos[o]) for n, o in zip(nb, owner)) < 0.15
    assert tracker.n_tracks == 2


def test_track_confirmation_coasting_and_deletion():
    tracker = NeighbourTracker(8.0, confirm_hits=3, confirm_vel_sigma_m_s=math.inf, timeout_s=0.5)   # hit count only
    pts = np.array([[2.0, 0.0, 0.0]])
    own = np.zeros(3)
    assert tracker.update(LidarScan(0.0, pts), own) == []              # tentative
    assert tracker.update(LidarScan(0.02, pts), own) == []
    nb = tracker.update(LidarScan(0.04, pts), own)
    assert len(nb) == 1 and nb[0].position_m == pytest.approx([2.0 + 2 / 3 * REFLECTOR_RADIUS_M, 0, 0], abs=1e-6)
    nb = tracker.update(LidarScan(0.4, np.zeros((0, 3))), own)          # empty scans: coast
    assert len(nb) == 1 and nb[0].age_s == pytest.approx(0.36)
    assert tracker.update(None, own, t_s=0.6) == []                   # > timeout: deleted
    assert tracker.n_tracks == 0
    # A single spurious return never becomes a neighbour.
    t2 = NeighbourTracker(8.0)
    assert t2.update(LidarScan(0.0, np.array([[1.0, 1.0, 0.0]])), own) == []
    for k in range(1, 20):
        assert t2.update(LidarScan(k * DT, np.zeros((0, 3))), own) == []
    # Out of the perception range: tracked but not reported.
    t3 = NeighbourTracker(3.0, confirm_hits=1, confirm_vel_sigma_m_s=math.inf)
    assert t3.update(LidarScan(0.0, np.array([[3.5, 0.0, 0.0]])), own) == []


def test_payload_tracker_under_noise_and_30_percent_misses():
    suite = SensorSuite(mission(1, camera_miss_rate=0.3), np.random.default_rng(3))
    tracker = PayloadTracker()
    rng = np.random.default_rng(4)
    errs, verrs, raw = [], [], []
    for k in range(1500):
        t = k * DT
        own = np.array([0.5 * t, 0.0, 10.0])
        pay = own + [0.3 * math.sin(1.5 * t), 0.2 * math.cos(1.5 * t), -2.0]          # swinging below
        pay_v = np.array([0.5 + 0.45 * math.cos(1.5 * t), -0.3 * math.sin(1.5 * t), 0.0])
        det = suite.sample(state([own], t_s=t, payload=pay))[0].payload
        p, v = tracker.update(det, own + rng.normal(0, 0.02, 3), t)
        if det.detected:
            raw.append(np.linalg.norm(own + det.bearing_unit * det.distance_m - pay))
        if t > 2.0:
            errs.append(np.linalg.norm(p - pay))
            verrs.append(np.linalg.norm(v - pay_v))
    errs, raw = np.array(errs), np.array(raw)
    assert np.sqrt(np.mean(raw ** 2)) > 0.09                      # the camera alone is ~0.11 m RMS
    assert np.sqrt(np.mean(errs ** 2)) < 0.07 and np.percentile(errs, 95) < 0.12
    assert np.sqrt(np.mean(np.square(verrs))) < 0.3


def test_payload_tracker_coasts_then_reports_lost_and_reacquires():
    tr = PayloadTracker(timeout_s=1.0)
    own = np.array([0.0, 0.0, 10.0])
    down = np.array([0.0, 0.0, -1.0])
    for k in range(50):   # payload moving east at 0.5 m/s, 2 m below
        t = k * DT
        b = np.array([0.5 * t, 0.0, -2.0])
        tr.update(PayloadDetection(t, True, b / np.linalg.norm(b), float(np.linalg.norm(b))), own, t)
    p, v = tr.update(PayloadDetection(1.5, False), own, 1.5)          # 0.5 s of missed frames
    assert p == pytest.approx([0.75, 0.0, 8.0], abs=0.1) and v[0] == pytest.approx(0.5, abs=0.15)
    assert tr.update(None, own, 2.05) == (None, None)                   # > 1 s without a detection
    p, _ = tr.update(PayloadDetection(2.1, True, down, 2.0), own, 2.1)
    assert p == pytest.approx([0.0, 0.0, 8.0], abs=1e-9)                # re-initialised on the detection
    # A wild detection (false positive 3 m away) is gated out.
    p, _ = tr.update(PayloadDetection(2.12, True, np.array([1.0, 0.0, 0.0]), 3.0), own, 2.12)
    assert tr.rejected == 1 and np.linalg.norm(p - [0, 0, 8]) < 0.05
    # But three in a row that agree mean the payload really is there: re-initialise on it.
    far = np.array([1.5, 0.0, -1.5])
    for k in range(3):
        t = 2.14 + k * DT
        p, _ = tr.update(PayloadDetection(t, True, far / np.linalg.norm(far), float(np.linalg.norm(far))), own, t)
    assert tr.reinits == 1 and p == pytest.approx(own + far, abs=1e-9)


def test_payload_tracker_cable_geometry_measurement():
    cam_only, both = PayloadTracker(), PayloadTracker(cable_length_m=2.0, anchor_to_centre_m=0.1)
    own = np.array([0.0, 0.0, 10.0])
    truth = np.array([0.0, 0.0, 10.0 - 0.12 - 2.0 - 0.1])
    rng = np.random.default_rng(5)
    e1, e2 = [], []
    for k in range(500):
        t = k * DT
        rel = truth - own
        d = np.linalg.norm(rel) * (1 + 0.05 * rng.normal())
        det = PayloadDetection(t, True, rel / np.linalg.norm(rel), d)
        ten = TensionReading(t, 10.0, np.array([0.0, 0.0, -1.0]), True)
        e1.append(np.linalg.norm(cam_only.update(det, own, t)[0] - truth))
        e2.append(np.linalg.norm(both.update(det, own, t, tension=ten)[0] - truth))
    assert np.sqrt(np.mean(np.square(e2[50:]))) < 0.75 * np.sqrt(np.mean(np.square(e1[50:])))


def test_cable_force_filter_noise_step_and_release():
    est = CableForceEstimator(cutoff_hz=5.0)
    rng = np.random.default_rng(6)
    d = np.array([0.6, 0.0, -0.8])
    out = [est.update(TensionReading(k * DT, 10.0 + 0.2 * rng.normal(), d, True)) for k in range(500)]
    out = np.array(out[50:])
    assert out.mean(axis=0) == pytest.approx(10.0 * d, abs=0.02)
    assert np.linalg.norm(out - 10 * d, axis=1).std() < 0.15          # raw noise 0.2 N
    for k in range(500, 510):                                         # step 10 -> 20 N, 0.2 s
        f = est.update(TensionReading(k * DT, 20.0, d, True))
    assert np.linalg.norm(f) == pytest.approx(20.0, rel=0.01) and est.tension_n == pytest.approx(20.0, rel=0.01)
    f = est.update(TensionReading(510 * DT, 0.1, d, False))
    assert np.all(f == 0.0) and not est.attached


def test_facade_with_simulated_sensors_builds_observation():
    m = mission(3)
    suite = SensorSuite(m, np.random.default_rng(7))
    per = Perception.for_robot(m, 1)
    pos = np.array([[0, 0, 10.0], [2.0, 0.5, 10.0], [-1.0, 2.0, 10.2]])
    pay = np.array([0.3, 0.8, 8.0])
    for k in range(100):
        fr = suite.sample(state(pos, t_s=k * DT, payload=pay, tension=[15.0, 15.0, 15.0]))[0]
        out = per.update(fr, pos[0], np.zeros(3))
    obs = out.observation(pos[0], np.zeros(3))
    assert isinstance(obs, Observation) and obs.t_s == pytest.approx(99 * DT)
    got = sorted(n.position_m.tolist() for n in obs.neighbours)
    np.testing.assert_allclose(got, sorted(pos[1:].tolist()), atol=0.08)
    assert np.linalg.norm(obs.payload_position_m - pay) < 0.1
    hook = pos[0] + [0, 0, -0.12]
    u = (pay + [0, 0, 0.1] - hook) / np.linalg.norm(pay + [0, 0, 0.1] - hook)
    np.testing.assert_allclose(obs.cable_force_n, 15.0 * u, atol=0.3)
    # Frames with no LiDAR/camera (perception dropout) coast; frame None with t_s too.
    out = per.update(None, pos[0], np.zeros(3), t_s=100 * DT)
    assert len(out.neighbours) == 2 and out.payload_position_m is not None
    out = per.update(None, pos[0], np.zeros(3), t_s=100 * DT + 1.2)
    assert out.neighbours == [] and out.payload_position_m is None


def test_bad_inputs_do_not_poison_the_filters():
    m = mission(2)
    suite = SensorSuite(m, np.random.default_rng(10))
    per = Perception.for_robot(m, 1)
    pos = np.array([[0, 0, 10.0], [2.0, 0.0, 10.0]])
    nan3 = np.full(3, np.nan)
    for k in range(30):
        fr = suite.sample(state(pos, t_s=k * DT, payload=(0.0, 0.0, 8.0), tension=[12.0, 12.0]))[0]
        if k % 3 == 0:                       # own position unknown on some cycles
            out = per.update(fr, nan3, nan3)
            continue
        if k % 5 == 0:                       # corrupt values from a driver
            fr.lidar.points_m = np.vstack([fr.lidar.points_m, [np.nan, 1.0, 0.0]])
            fr.payload.bearing_unit = nan3
            fr.tension.tension_n = float("nan")
        out = per.update(fr, pos[0], np.zeros(3))
    assert len(out.neighbours) == 1 and np.isfinite(out.neighbours[0].position_m).all()
    assert np.linalg.norm(out.neighbours[0].position_m - pos[1]) < 0.1
    assert np.isfinite(out.payload_position_m).all() and np.isfinite(out.cable_force_n).all()
    assert np.linalg.norm(out.cable_force_n) == pytest.approx(12.0, abs=0.5)


def test_kalman_steps_equal_the_textbook_equations_on_random_sequences():
    """cv_predict / cv_gated_update against x = F x, P = F P F' + Q and K = P H' S^-1,
    x += K y, P = (I - K H) P (I - K H)' + K R K' written out with numpy (random P, R, dt)."""
    from flightstack.perception.kernels import cv_gated_update, cv_model, cv_predict
    rng = np.random.default_rng(20)
    h = np.hstack([np.eye(3), np.zeros((3, 3))])
    a = rng.normal(size=(6, 6))
    x, P = rng.normal(0, 3, 6), a @ a.T + 0.1 * np.eye(6)
    xr, pr = x.copy(), P.copy()
    accepted = 0
    for step in range(200):
        dt, var = float(rng.uniform(0.005, 0.2)), float(rng.uniform(0.1, 5.0))
        f, q = cv_model(dt, var)
        q1 = var * np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
        np.testing.assert_allclose(q, np.kron(q1, np.eye(3)), rtol=1e-14, atol=0)
        np.testing.assert_array_equal(f, np.eye(6) + np.kron([[0, dt], [0, 0]], np.eye(3)))
        cv_predict(x[None], P[None], f, q)
        xr, pr = f @ xr, f @ pr @ f.T + q
        b = rng.normal(size=(3, 3))
        r = b @ b.T + 0.01 * np.eye(3)
        z = xr[:3] + rng.normal(0, 0.5 if step % 7 else 50.0, 3)      # now and then far off: gated out
        s_ = h @ pr @ h.T + r
        y = z - xr[:3]
        ok = cv_gated_update(x, P, z, r, 16.27)
        assert ok == (y @ np.linalg.solve(s_, y) <= 16.27)
        if ok:
            k = pr @ h.T @ np.linalg.inv(s_)
            a_ = np.eye(6) - k @ h
            xr, pr = xr + k @ y, a_ @ pr @ a_.T + k @ r @ k.T
            accepted += 1
        np.testing.assert_allclose(x, xr, rtol=0, atol=1e-9)
        np.testing.assert_allclose(P, pr, rtol=0, atol=1e-9)
    assert 100 < accepted < 200
    assert np.allclose(P, P.T, atol=1e-12) and np.linalg.eigvalsh(P).min() > 0


def test_fast_paths_equal_kdtree_and_hungarian():
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial import cKDTree
    from flightstack.perception.kernels import close_pairs, nearest_assignment
    rng = np.random.default_rng(23)
    n_simple = 0
    for trial in range(200):
        k = int(rng.integers(2, 90))
        pts = rng.uniform(-2, 2, (k, 3))
        a = {tuple(p) for p in close_pairs(pts, 0.4).tolist()}
        b = {tuple(sorted(p)) for p in cKDTree(pts).query_pairs(0.4, output_type="ndarray").tolist()}
        assert a == b
        m, c = int(rng.integers(1, 12)), int(rng.integers(1, 12))
        tr, z = rng.uniform(-3, 3, (m, 3)), rng.uniform(-3, 3, (c, 3))
        rows, cols, dist, ok = nearest_assignment(tr, z)
        cost = np.linalg.norm(tr[:, None] - z[None], axis=2)
        r_ref, c_ref = linear_sum_assignment(cost)
        if ok:
            n_simple += 1
            assert rows.tolist() == r_ref.tolist() and cols.tolist() == c_ref.tolist()
            np.testing.assert_allclose(dist, cost[r_ref, c_ref], rtol=1e-12)
    assert 20 < n_simple < 200          # both the shortcut and the fallback were exercised


def test_a_track_is_reported_once_its_velocity_is_known():
    """The law damps on the neighbours' velocities: a track is confirmed only when the filter's
    velocity sigma is at most confirm_vel_sigma_m_s, not after a bare hit count (3 hits at 50 Hz
    leave 1.3 of the prior's 2 m/s; a 3-hit track of a hovering neighbour seen with 5 cm centroid
    jitter reported 0.6 m/s)."""
    jitter = [0.0, 0.05, -0.04, 0.03, -0.05, 0.04, -0.03, 0.05, -0.04, 0.02, -0.03, 0.04]
    own = np.zeros(3)
    for dt, hits_needed in ((0.02, 7), (0.06, 4)):
        tracker = NeighbourTracker(8.0)          # defaults: confirm_hits 3, confirm_vel_sigma_m_s 0.5
        for k, y in enumerate(jitter):
            nb = tracker.update(LidarScan(k * dt, np.array([[2.0, y, 0.0]])), own)
            if nb:
                break
        assert k + 1 == hits_needed
        assert np.sqrt(np.max(np.diag(tracker.tracks.P[0])[3:])) <= 0.5
        assert np.linalg.norm(nb[0].velocity_m_s) < 0.3        # 3 hits: 0.60 m/s


def test_tracker_takes_lists_and_strided_points_as_it_takes_the_sensors_arrays():
    """The tracker passes the sensors' own (k, 3) float64 arrays straight to its kernel; anything
    else (lists, float32, a strided view, a flat array) is converted first to the same result."""
    rng = np.random.default_rng(3)
    centres = np.array([[2.0, 0.0, 0.0], [-1.0, 2.5, 0.0]])     # returns relative to the own position
    own = np.array([0.0, 0.0, 10.0])
    fast, other = NeighbourTracker(8.0), NeighbourTracker(8.0)
    for step in range(30):
        t = 0.02 * step
        pts = np.repeat(centres + [0.1 * t, 0.0, 0.0], 4, axis=0) + rng.normal(0.0, 0.02, (8, 3))
        strided = np.asfortranarray(pts) if step % 3 == 0 else pts.ravel() if step % 3 == 1 else pts.tolist()
        a = fast.update(LidarScan(t, pts), own, t_s=t)
        b = other.update(LidarScan(t, strided), own.tolist(), t_s=t)
        assert [(n.track_id, n.position_m.tolist(), n.velocity_m_s.tolist(), n.age_s) for n in a] == \
               [(n.track_id, n.position_m.tolist(), n.velocity_m_s.tolist(), n.age_s) for n in b]
    assert [n.track_id for n in a] == [1, 2]
    seen = centres + [0.1 * 0.58, 0.0, 0.0]                     # the returns' centroid at the last scan
    behind = seen + fast.centroid_offset_m * seen / np.linalg.norm(seen, axis=1, keepdims=True)
    assert np.allclose([n.position_m for n in a], own + behind, atol=0.05)
