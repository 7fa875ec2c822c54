"""Properties of the trackers that hold for any correct implementation: a stationary neighbour's
estimate converges within the measurement noise, tracks go after their timeouts, duplicates
merge, the range and gate may change on a live tracker, a lost own position or a stalled clock
leaves the tracks alone, the payload tracker's gate / re-init / timeout rules."""
import math

import numpy as np
import pytest

from flightstack.perception.neighbours import NeighbourTracker
from flightstack.perception.payload import PayloadTracker
from protocol.constants import REFLECTOR_RADIUS_M
from protocol.messages import LidarScan, PayloadDetection
from test_perception_golden import reflector_returns

OWN = np.array([0.0, 0.0, 10.0])


def test_stationary_neighbour_estimate_converges_within_the_noise():
    """One neighbour 3 m away, 6 returns per scan (uniform on the near hemisphere, mean depth R/2,
    3 cm range noise): a scan's own centre estimate is off by a few cm; after 2 s the track's
    estimate is unbiased, well inside that spread, nearly still, and its position variance far
    below the measurement variance."""
    rng = np.random.default_rng(0)
    truth = OWN + [2.0, 2.0, 0.5]
    rel = truth - OWN
    u = rel / np.linalg.norm(rel)
    tr = NeighbourTracker(8.0, centroid_offset_m=REFLECTOR_RADIUS_M / 2)
    errs, raw, speeds = [], [], []
    for k in range(250):
        t = 0.02 * k
        pts = reflector_returns(rel, rng, radius=REFLECTOR_RADIUS_M, noise=0.03)
        nb = tr.update(LidarScan(t, pts), OWN)
        if t >= 2.0:
            assert len(nb) == 1 and nb[0].track_id == 1 and nb[0].age_s == 0.0
            errs.append(nb[0].position_m - truth)
            raw.append(OWN + pts.mean(axis=0) + REFLECTOR_RADIUS_M / 2 * u - truth)
            speeds.append(np.linalg.norm(nb[0].velocity_m_s))
    errs, raw = np.array(errs), np.array(raw)
    rms, raw_rms = np.sqrt(np.mean(np.sum(errs ** 2, axis=1))), np.sqrt(np.mean(np.sum(raw ** 2, axis=1)))
    assert 0.02 < raw_rms < 0.1 and rms < 0.6 * raw_rms
    assert np.linalg.norm(errs.mean(axis=0)) < 0.01 and np.sqrt(np.mean(np.square(speeds))) < 0.1
    var = np.diag(tr.tracks.P[0])[:3]
    assert (var < 0.05 ** 2 / 4).all()


@pytest.mark.parametrize("confirm_hits", [1, 3])
def test_tracks_are_dropped_after_their_timeout(confirm_hits):
    """A confirmed track coasts (reported, age growing) up to timeout_s after its last scan and is
    gone just after; a tentative one (single return) goes after tentative_timeout_s."""
    tr = NeighbourTracker(8.0, confirm_hits=confirm_hits, confirm_vel_sigma_m_s=math.inf, timeout_s=0.5,
                         tentative_timeout_s=0.25)
    pts = np.array([[2.0, 0.0, 0.0]])
    for k in range(confirm_hits):
        nb = tr.update(LidarScan(0.02 * k, pts), OWN)
    last = 0.02 * (confirm_hits - 1)
    assert len(nb) == 1
    nb = tr.update(None, OWN, t_s=last + 0.49)
    assert len(nb) == 1 and nb[0].age_s == pytest.approx(0.49)
    assert tr.update(None, OWN, t_s=last + 0.51) == [] and tr.n_tracks == 0
    tr.update(LidarScan(1.0, np.array([[0.0, 3.0, 0.0]])), OWN)          # tentative (unless confirm_hits 1)
    tr.update(LidarScan(1.24, np.zeros((0, 3))), OWN)
    assert tr.n_tracks == 1
    tr.update(LidarScan(1.26, np.zeros((0, 3))), OWN)
    assert tr.n_tracks == (1 if confirm_hits == 1 else 0)


def test_duplicate_tracks_merge_keeping_the_older():
    """A neighbour seen as two clusters 0.5 m apart (two tracks, gate 0.2 m); as the second
    cluster closes in, its track follows, and once the two are within merge_m the younger goes
    and the older id stays."""
    tr = NeighbourTracker(8.0, confirm_hits=1, confirm_vel_sigma_m_s=math.inf, merge_m=0.3, gate_m=0.2)
    tr.update(LidarScan(0.0, np.array([[2.0, 0.0, 0.0]])), OWN)
    ids = []
    for k in range(1, 12):
        y = max(0.5 - 0.05 * (k - 1), 0.1)
        nb = tr.update(LidarScan(0.02 * k, np.array([[2.0, 0.0, 0.0], [2.0, y, 0.0]])), OWN)
        ids.append([n.track_id for n in nb])
    assert ids[0] == [1, 2] and ids[-1] == [1] and tr.n_tracks == 1
    assert ids.index([1]) >= 3                     # merged only once the tracks came within 0.3 m


def test_range_and_gate_changed_on_a_live_tracker():
    """Neighbours at 2, 4 and 6 m: range 5 reports two; set to 3 one (the others keep their
    tracks); back to 8 all three with their old ids. A gate of 0.01 m turns the next scan's
    measurements into new (tentative) tracks."""
    tr = NeighbourTracker(5.0, confirm_hits=1, confirm_vel_sigma_m_s=math.inf)
    pts = np.array([[2.0, 0.0, 0.0], [0.0, 4.0, 0.0], [-6.0, 0.0, 0.0]])
    assert [n.track_id for n in tr.update(LidarScan(0.0, pts), OWN)] == [1, 2]
    tr.range_m = 3.0
    assert [n.track_id for n in tr.update(LidarScan(0.02, pts), OWN)] == [1]
    tr.range_m = 8.0
    assert [n.track_id for n in tr.update(LidarScan(0.04, pts), OWN)] == [1, 2, 3]
    tr.gate_m, tr.confirm_hits, tr.merge_m = 0.01, 3, 0.01
    tr.update(LidarScan(0.06, pts + 0.05), OWN)
    assert tr.n_tracks == 6 and tr.tracks.confirmed.tolist() == [True] * 3 + [False] * 3


def test_lost_own_position_and_stalled_clock_leave_the_tracks_alone():
    tr = NeighbourTracker(8.0, confirm_hits=1, confirm_vel_sigma_m_s=math.inf)
    pts = np.array([[2.0, 0.0, 0.0]])
    tr.update(LidarScan(0.0, pts), OWN)
    tr.update(LidarScan(0.02, pts), OWN)
    before = tr.tracks.x.copy(), tr.tracks.last_t_s.copy()
    nb = tr.update(LidarScan(0.04, pts + 1.0), np.array([np.nan, 0.0, 10.0]))   # cannot place the scan
    assert len(nb) == 1 and tr.tracks.last_t_s[0] == before[1][0] and nb[0].age_s == pytest.approx(0.02)
    x_pred = tr.tracks.x.copy()
    np.testing.assert_allclose(x_pred[0, :3], before[0][0, :3] + 0.02 * before[0][0, 3:], atol=1e-12)
    tr.update(None, OWN, t_s=0.03)                                            # clock steps back: no predict
    np.testing.assert_array_equal(tr.tracks.x, x_pred)


def test_neighbour_outputs_are_copies_and_the_table_grows():
    tr = NeighbourTracker(50.0, confirm_hits=1, confirm_vel_sigma_m_s=math.inf)
    pts = np.array([[1.0 * k, 0.0, 0.0] for k in range(1, 41)])    # 40 neighbours > initial 16 rows
    a = tr.update(LidarScan(0.0, pts), np.zeros(3))
    assert tr.n_tracks == 40 and [n.track_id for n in a] == list(range(1, 41))
    first = a[0].position_m.copy()
    a[0].position_m[:] = 99.0                   # the caller's arrays are not the track table
    b = tr.update(LidarScan(0.02, pts), np.zeros(3))
    assert b[0].position_m == pytest.approx(first, abs=1e-3)
    assert tr.tracks.x[0, :3] == pytest.approx(first, abs=1e-3)
    assert [n.track_id for n in tr.neighbours()] == list(range(1, 41))


def test_payload_gate_reinit_and_timeout():
    """A detection 3 m off is rejected (state kept); three in a row re-initialise on it; no
    accepted detection for timeout_s -> lost, the next detection re-initialises exactly on it."""
    tr = PayloadTracker(timeout_s=1.0, reinit_after_rejects=3)
    down = np.array([0.0, 0.0, -1.0])
    for k in range(50):
        tr.update(PayloadDetection(0.02 * k, True, down, 2.0), OWN, 0.02 * k)
    p0, _ = tr.estimate()
    side = np.array([1.0, 0.0, -1.0]) / math.sqrt(2)
    for j in range(2):
        p, _ = tr.update(PayloadDetection(1.0 + 0.02 * j, True, side, 3.0), OWN, 1.0 + 0.02 * j)
        assert np.linalg.norm(p - p0) < 0.01 and tr.rejected == j + 1 and tr.reinits == 0
    p, v = tr.update(PayloadDetection(1.04, True, side, 3.0), OWN, 1.04)
    np.testing.assert_allclose(p, OWN + 3.0 * side, atol=1e-12)
    assert tr.reinits == 1 and np.all(v == 0.0)
    assert tr.update(PayloadDetection(2.0, False), OWN, 2.0)[0] is not None      # coasting, 0.96 s
    assert tr.update(None, OWN, 2.05) == (None, None) and tr.lost
    p, _ = tr.update(PayloadDetection(2.1, True, down, 2.0), OWN, 2.1)
    np.testing.assert_allclose(p, OWN + [0.0, 0.0, -2.0], atol=1e-12)


def test_payload_estimate_converges_within_the_camera_noise():
    """A still payload 2 m below, camera depth noise 5 % (0.1 m) and 1 deg bearing: the filtered
    estimate after 3 s is well inside the raw measurement's spread."""
    rng = np.random.default_rng(3)
    tr = PayloadTracker()
    truth = OWN + [0.3, -0.2, -2.0]
    rel = truth - OWN
    errs, raw = [], []
    for k in range(300):
        t = 0.02 * k
        b = rel / np.linalg.norm(rel) + rng.normal(0, math.radians(1.0), 3)
        d = float(np.linalg.norm(rel)) * (1 + 0.05 * rng.normal())
        p, _ = tr.update(PayloadDetection(t, True, b / np.linalg.norm(b), d), OWN, t)
        raw.append(np.linalg.norm(OWN + b / np.linalg.norm(b) * d - truth))
        if t >= 3.0:
            errs.append(np.linalg.norm(p - truth))
    assert np.sqrt(np.mean(np.square(errs))) < 0.5 * np.sqrt(np.mean(np.square(raw)))
