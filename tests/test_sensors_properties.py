"""Properties of the simulated sensors on random swarms: the LiDAR returns exactly the robots
within range and inside the body-frame FOV (nothing beyond range, nothing outside the FOV, each
visible robot's returns on its reflector), small and large swarms alike; the camera never
detects beyond its range or above its horizon; the load cell never reads a negative tension."""
import math

import numpy as np
import pytest

from protocol.constants import REFLECTOR_RADIUS_M
from sim.sensors import SensorSuite
from sim.sensors.kernels import visible_pairs
from test_sensors import mission, state

LO, HI = math.sin(math.radians(-7.0)), math.sin(math.radians(53.0))


def brute_force_visible(pos, body_z, range_m, min_range_m=0.1):
    """{(src, dst)} by the definition, over every ordered pair."""
    out = set()
    for s in range(len(pos)):
        for t in range(len(pos)):
            rel = pos[t] - pos[s]
            d = float(np.linalg.norm(rel))
            if t != s and min_range_m <= d <= range_m[s] and LO <= rel @ body_z[s] / max(d, 1e-9) <= HI:
                out.add((s, t))
    return out


def random_swarm(rng, n, extent_m, min_separation_m=0.0):
    pos = np.c_[rng.uniform(0, extent_m, (n, 2)), rng.uniform(8, 12, n)]
    for i in range(1, n):                   # re-draw robots closer than min_separation_m to an earlier one
        while np.min(np.linalg.norm(pos[:i] - pos[i], axis=1)) < min_separation_m:
            pos[i] = np.r_[rng.uniform(0, extent_m, 2), rng.uniform(8, 12)]
    tilt = rng.normal(0, 0.2, (n, 3)) + [0, 0, 1]
    return pos, tilt / np.linalg.norm(tilt, axis=1)[:, None]


def test_pair_search_equals_the_definition_on_random_swarms():
    rng = np.random.default_rng(11)
    seen = cut = 0
    for trial in range(120):
        n = int(rng.integers(2, 40)) if trial % 4 else int(rng.integers(100, 160))
        pos, body_z = random_swarm(rng, n, 12.0 if n < 40 else 40.0)
        if trial % 10 == 0:
            pos[1] = pos[0]                                   # coincident robots (below min range)
        if trial % 7 == 0:
            pos[:, 0] = 3.0                                   # everyone on one line: sweep along y
        range_m = rng.choice([0.5, 4.0, 8.0], n)
        src, dst, rel, d = visible_pairs(pos, body_z, range_m, 0.1, LO, HI)
        want = brute_force_visible(pos, body_z, range_m)
        assert list(zip(src.tolist(), dst.tolist())) == sorted(want)        # exactly, in (src, dst) order
        np.testing.assert_array_equal(rel, pos[dst] - pos[src])
        np.testing.assert_allclose(d, np.linalg.norm(rel, axis=1), rtol=1e-15)
        seen += len(want)
        cut += n * (n - 1) - len(want)
    assert seen > 3000 and cut > 10000


@pytest.mark.parametrize("n, extent_m", [(8, 10.0), (150, 40.0)])
def test_lidar_returns_only_robots_in_range_and_fov(n, extent_m):
    """Random tilted robots, no dropout: every robot's returns come from exactly the robots the
    definition says it sees, 6 per robot, on their reflectors (within the 3 cm noise x 4), never
    farther than range + R + noise."""
    rng = np.random.default_rng(n)
    m = mission(n, lidar_dropout=0.0, lidar_noise_m=0.03, lidar_range_m=6.0)
    suite = SensorSuite(m, np.random.default_rng(1))
    total = 0
    for trial in range(3):
        pos, body_z = random_swarm(rng, n, extent_m, min_separation_m=1.0)
        # quaternions turning z onto body_z (about the horizontal axis z x body_z)
        axis = np.cross([0.0, 0.0, 1.0], body_z)
        s = np.linalg.norm(axis, axis=1)
        ang = np.arctan2(s, body_z[:, 2])
        axis = axis / np.maximum(s, 1e-12)[:, None]
        q = np.c_[axis * np.sin(ang / 2)[:, None], np.cos(ang / 2)]
        frames = suite.sample(state(pos, t_s=0.02 * trial, quat_xyzw=q))
        want = brute_force_visible(pos, body_z, np.full(n, 6.0))
        for i, f in enumerate(frames):
            pts = f.lidar.points_m + pos[i]
            owner = np.argmin(np.linalg.norm(pts[:, None] - pos[None], axis=2), axis=1) if len(pts) else []
            assert set(owner) == {t for s_, t in want if s_ == i} and len(pts) == 6 * len(set(owner))
            if len(pts):
                assert (np.abs(np.linalg.norm(pts - pos[owner], axis=1) - REFLECTOR_RADIUS_M) < 0.12).all()
                assert (np.linalg.norm(f.lidar.points_m, axis=1) <= 6.0 + REFLECTOR_RADIUS_M + 0.12).all()
            total += len(pts)
    assert total > 100


def test_camera_and_load_cell_limits_on_random_states():
    rng = np.random.default_rng(5)
    n = 40
    suite = SensorSuite(mission(n, camera_miss_rate=0.1, load_cell_noise_n=0.5), np.random.default_rng(2))
    horizon = math.sin(math.radians(15.0))
    dets = rel_seen = 0
    for trial in range(30):
        pos = np.c_[rng.uniform(-20, 20, (n, 2)), rng.uniform(0.5, 15, n)]
        pay = np.array([0.0, 0.0, rng.uniform(0, 10)])
        att = rng.random(n) < 0.8
        frames = suite.sample(state(pos, t_s=0.02 * trial, payload=pay, tension=rng.uniform(-1, 30, n), attached=att))
        for i, f in enumerate(frames):
            rel = pay - pos[i]
            d = np.linalg.norm(rel)
            if f.payload.detected:
                dets += 1
                assert 0.2 <= d <= 25.0 and rel[2] / d <= horizon + 0.05        # 1 deg noise margin
                assert abs(np.linalg.norm(f.payload.bearing_unit) - 1.0) < 1e-12 and f.payload.distance_m > 0
            elif 0.3 < d < 24.0 and rel[2] / d < horizon - 0.05:
                rel_seen += 1                                                  # a miss (10 %)
            assert f.tension.tension_n >= 0.0 and f.tension.attached == att[i]
            if not att[i]:
                assert f.tension.direction_unit.tolist() == [0.0, 0.0, -1.0]
    assert dets > 500 and 0.05 < rel_seen / (dets + rel_seen) < 0.15
