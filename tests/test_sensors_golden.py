"""Golden frames of the simulated sensor suite: SensorSuite.sample over a few world states with
fixed seeds (geometric LiDAR with tilted robots and attitude-estimate error, a released cable, a
payload out of view, a perception dropout; a 60-robot swarm; raycast mode in a small PyBullet
world), compared with frames recorded in tests/golden/sensors_frames.json before the per-sensor
numpy twins were removed (tolerance 1e-9: the draws and the arithmetic are the same).

    PYTHONPATH=. python tests/test_sensors_golden.py --record
"""
from __future__ import annotations

import json
import math
import sys

import numpy as np
import pybullet as p

from sim.sensors import SensorSuite
from test_perception_golden import assert_matches, load, rounded, save
from test_sensors import estimate, mission, state


def frame_record(f) -> dict:
    out = {"t": f.t_s}
    if f.lidar is not None:
        out["lidar"] = [f.lidar.range_m, f.lidar.points_m.tolist()]
    if f.payload is not None:
        out["payload"] = [bool(f.payload.detected), list(map(float, f.payload.bearing_unit)), float(f.payload.distance_m)]
    if f.tension is not None:
        out["tension"] = [float(f.tension.tension_n), list(map(float, f.tension.direction_unit)), bool(f.tension.attached)]
    return out


def ring(n: int, radius: float, t: float) -> np.ndarray:
    a = 2 * np.pi * np.arange(n) / n + 0.1 * t
    return np.c_[radius * np.cos(a), radius * np.sin(a), 10.0 + 0.3 * np.sin(np.arange(n) + t)]


def geometric_case() -> list:
    """6 robots on a 2.5 m ring, 8 frames: tilted robots, attitude-estimate error on some, one
    cable released from frame 3, the payload out of robot 5's view, robot 2 in a dropout."""
    n = 6
    suite = SensorSuite(mission(n, camera_miss_rate=0.2), np.random.default_rng(41))
    rng = np.random.default_rng(42)
    out = []
    for k in range(8):
        t = 0.02 * k
        pos = ring(n, 2.5, t)
        pos[4, 2] = 7.0                                  # robot 5 below the payload: not in its view
        tilt = rng.normal(0, 0.08, (n, 3))
        q = np.c_[tilt, np.ones(n)]
        q /= np.linalg.norm(q, axis=1)[:, None]
        est_err = rng.normal(0, 0.01, (n, 3)) * (np.arange(n) % 2)[:, None]
        q_est = np.c_[q[:, 3], q[:, :3] + est_err]       # w, x, y, z
        if k == 4:
            suite.set_dropout(1, until_t_s=0.12)
        st = state(pos, t_s=t, quat_xyzw=q, payload=(0.3, -0.2, 8.0), tension=np.linspace(5, 15, n),
                   attached=np.arange(n) != 2 if k >= 3 else None)
        frames = suite.sample(st, [estimate(qe) for qe in q_est])
        out.append([frame_record(f) for f in frames])
    return out


def large_swarm_case() -> dict:
    """60 robots on a jittered grid (the large-swarm pair search), 2 frames: per robot the
    number of returns, their sum, and the camera and load-cell readings."""
    rng = np.random.default_rng(43)
    n = 60
    g = np.array([(i, j) for i in range(8) for j in range(8)][:n], dtype=float) * 2.0
    base = np.c_[g, np.full(n, 10.0)] + rng.uniform(-0.3, 0.3, (n, 3))
    suite = SensorSuite(mission(n, lidar_range_m=4.0), np.random.default_rng(44))
    out = []
    for k in range(2):
        frames = suite.sample(state(base + 0.05 * k, t_s=0.02 * k, payload=(7.0, 7.0, 8.0), tension=np.full(n, 8.0)))
        out.append([[len(f.lidar.points_m), f.lidar.points_m.sum(axis=0).tolist(), frame_record(f)["payload"],
                     frame_record(f)["tension"]] for f in frames])
    return {"frames": out}


def raycast_case() -> list:
    """4 robots (0.46 m boxes) and a payload box in a PyBullet world, raycast mode, 3 scans."""
    cid = p.connect(p.DIRECT)
    try:
        p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.23, 0.23, 0.12], physicsClientId=cid)
        pos = np.array([(0, 0, 3), (3, 0, 3), (6, 0, 3), (0, 3, 3.5)], dtype=float)
        ids = [p.createMultiBody(1.0, box, basePosition=x.tolist(), physicsClientId=cid) for x in pos]
        pay = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.15, 0.15, 0.1], physicsClientId=cid)
        p.createMultiBody(1.0, pay, basePosition=(0.5, 0.5, 1.0), physicsClientId=cid)
        suite = SensorSuite(mission(4, mode="raycast", lidar_dropout=0.1, lidar_noise_m=0.01), np.random.default_rng(45),
                            bullet=(cid, ids))
        out = []
        for k in range(3):
            frames = suite.sample(state(pos, t_s=0.1 * k, payload=(0.5, 0.5, 1.0), tension=[3.0] * 4))
            out.append([frame_record(f) for f in frames])
        return out
    finally:
        p.disconnect(cid)


CASES = {"geometric": geometric_case, "large_swarm": large_swarm_case, "raycast": raycast_case}


def test_sensor_suite_reproduces_golden_frames():
    want = load("sensors_frames")
    for name, make in CASES.items():
        assert_matches(json.loads(json.dumps(rounded(make()))), want[name], name)


def test_golden_frames_cover_the_cases():
    g = load("sensors_frames")["geometric"]
    assert any("lidar" not in f for frame in g for f in frame)                      # dropout
    assert any(not f["tension"][2] for frame in g for f in frame)                   # released
    assert any(not f["payload"][0] for frame in g for f in frame if "payload" in f)  # not detected
    assert sum(len(f["lidar"][1]) for frame in g for f in frame if "lidar" in f) > 500
    assert all(math.isnan(f["payload"][2]) == (not f["payload"][0]) for frame in g for f in frame if "payload" in f)
    r = load("sensors_frames")["raycast"]
    assert all(len(r[0][i]["lidar"][1]) > 0 for i in range(4))


if __name__ == "__main__":
    if "--record" not in sys.argv:
        sys.exit("usage: PYTHONPATH=. python tests/test_sensors_golden.py --record")
    save("sensors_frames", {name: make() for name, make in CASES.items()})
