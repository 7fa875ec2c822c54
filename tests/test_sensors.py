"""Simulated sensors: LiDAR FOV/range/noise/dropout (geometric and raycast), camera, load cell."""
import math

import numpy as np
import pybullet as p
import pytest
from scipy.spatial.transform import Rotation

from protocol.constants import REFLECTOR_RADIUS_M
from protocol.messages import SensorFrame
from mission.schema import Mission
from sim.autopilot.api import FlightMode, LandedState, VehicleEstimate
from sim.sensors import SensorSuite
from sim.state import WorldState


def mission(n, **sensors):
    """n robots on a ring at least 0.55 m apart with cables that reach (the schema refuses
    overlapping or stretched starts); up to 13 robots the default ring and cables."""
    ring = max(0.6 * 2.02, n * 0.55 / (2 * math.pi))
    robots = dict(count=n) if n <= 13 else dict(count=n, ring_radius_m=ring, defaults=dict(cable_length_m=ring + 0.5))
    return Mission.model_validate(dict(name="t", payload=dict(mass_kg=2.0), robots=robots, sensors=sensors))


def state(pos, t_s=0.0, quat_xyzw=None, payload=(0.0, 0.0, 0.0), tension=None, attached=None):
    pos = np.asarray(pos, dtype=float).reshape(-1, 3)
    n = len(pos)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)) if quat_xyzw is None else np.asarray(quat_xyzw, dtype=float)
    z = np.zeros((n, 3))
    return WorldState(t_s=t_s, robot_pos_m=pos, robot_vel_m_s=z, robot_quat_xyzw=q, robot_omega_rad_s=z,
                      robot_accel_m_s2=z, hook_pos_m=pos + [0.0, 0.0, -0.12], payload_pos_m=np.asarray(payload, float),
                      payload_vel_m_s=np.zeros(3), payload_quat_xyzw=np.array([0.0, 0.0, 0.0, 1.0]),
                      tension_n=np.zeros(n) if tension is None else np.asarray(tension, float),
                      attached=np.ones(n, bool) if attached is None else np.asarray(attached, bool),
                      wind_m_s=z, rotor_speed_rad_s=np.zeros((n, 4)))


def estimate(quat_wxyz):
    z = np.zeros(3)
    return VehicleEstimate(0.0, z, z, z, np.asarray(quat_wxyz, float), z, True, FlightMode.OFFBOARD, LandedState.IN_AIR)


def at_elevation(d_m, el_deg, az_deg=0.0, origin=(0.0, 0.0, 10.0)):
    e, a = math.radians(el_deg), math.radians(az_deg)
    return np.asarray(origin) + d_m * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def seen(suite, st, i=0):
    return len(suite.sample(st)[i].lidar.points_m) > 0


def test_lidar_range_and_vertical_fov_boundaries():
    suite = SensorSuite(mission(2, lidar_dropout=0.0, lidar_noise_m=0.0, lidar_range_m=8.0), np.random.default_rng(0))
    o = (0.0, 0.0, 10.0)
    for el, expect in [(0.0, True), (52.5, True), (53.5, False), (-6.5, True), (-7.5, False), (-60.0, False), (80.0, False)]:
        assert seen(suite, state([o, at_elevation(5.0, el, 30.0)])) == expect, el
    assert seen(suite, state([o, at_elevation(7.9, 10.0)]))
    assert not seen(suite, state([o, at_elevation(8.1, 10.0)]))
    # The FOV is in the body frame: a robot pitched 10 deg nose-up towards the target sees it at
    # 60 deg above the world horizon (50 deg in body) but not at -2 deg (-12 deg in body).
    tilt = Rotation.from_euler("y", -10, degrees=True).as_quat()   # nose up: body +x tilts upwards
    q = np.array([tilt, [0, 0, 0, 1.0]])
    assert seen(suite, state([o, at_elevation(5.0, 60.0)], quat_xyzw=q))
    assert not seen(suite, state([o, at_elevation(5.0, -2.0)], quat_xyzw=q))


def test_wide_vertical_fov_sees_the_lower_ring_neighbour_of_a_tilted_robot():
    """The fault campaign's contact geometry (docs/PERCEPTION.md "A LiDAR that sees the ring"):
    a ring neighbour 1.1 m away horizontally, 54 deg off the robot's inward direction and 0.3 m
    lower, seen from a robot tilted 20 deg outwards, is at -26.2 deg in the body frame (-15.3
    deg level): outside the MID360's -7 deg lower edge (the mission default), inside a 90 deg
    (+-45 deg, OS0-class) spinning LiDAR's. The lower robot sees the upper one with both. The
    wide sensor gives up the top: a neighbour 50.5 deg above is seen only by the MID360."""
    o = np.array([0.0, 0.0, 10.0])                  # the payload lies towards -x: outwards is +x
    az = math.radians(180.0 - 54.0)
    lower = o + [1.1 * math.cos(az), 1.1 * math.sin(az), -0.3]
    outward_tilt = Rotation.from_euler("y", 20, degrees=True).as_quat()   # body z leans towards +x
    level = [0.0, 0.0, 0.0, 1.0]
    rel = lower - o
    body_z = Rotation.from_quat(outward_tilt).apply([0.0, 0.0, 1.0])
    assert math.degrees(math.asin(rel @ body_z / np.linalg.norm(rel))) == pytest.approx(-26.2, abs=0.1)
    quiet = dict(lidar_dropout=0.0, lidar_noise_m=0.0)
    mid360 = SensorSuite(mission(2, **quiet), np.random.default_rng(0))
    os0 = SensorSuite(mission(2, lidar_fov_deg=(-45.0, 45.0), **quiet), np.random.default_rng(0))
    for q in (outward_tilt, level):
        st = state([o, lower], quat_xyzw=np.array([q, level]))
        assert not seen(mid360, st, 0) and seen(os0, st, 0)
        assert seen(mid360, st, 1) and seen(os0, st, 1)
    above = state([o, o + [0.7, 0.0, 0.85]])         # 50.5 deg up
    assert seen(mid360, above, 0) and not seen(os0, above, 0)


def test_per_robot_perception_range():
    m = Mission.model_validate(dict(name="t", payload=dict(mass_kg=2.0), sensors=dict(lidar_dropout=0.0),
                                    robots=dict(list=[dict(perception_range_m=1.5), dict()])))
    suite = SensorSuite(m, np.random.default_rng(0))
    frames = suite.sample(state([(0, 0, 10), (3.0, 0, 10)]))
    assert len(frames[0].lidar.points_m) == 0 and frames[0].lidar.range_m == 1.5
    assert len(frames[1].lidar.points_m) == 6 and frames[1].lidar.range_m == 8.0


def test_lidar_points_on_reflector_near_side_and_range_noise():
    suite = SensorSuite(mission(2, lidar_dropout=0.0, lidar_noise_m=0.0), np.random.default_rng(1))
    target = np.array([4.0, 3.0, 10.5])
    pts = suite.sample(state([(0, 0, 10), target]))[0].lidar.points_m + [0, 0, 10]
    assert pts.shape == (6, 3)
    np.testing.assert_allclose(np.linalg.norm(pts - target, axis=1), REFLECTOR_RADIUS_M, atol=1e-9)
    u = (target - [0, 0, 10]) / np.linalg.norm(target - [0, 0, 10])
    assert ((pts - target) @ u <= 1e-9).all()             # facing the sensor
    # Range noise: a point reflector (radius 0) at 5 m, noise 0.03 m.
    noisy = SensorSuite(mission(2, lidar_dropout=0.0, lidar_noise_m=0.03), np.random.default_rng(2))
    noisy.lidar.reflector_radius_m = 0.0
    st = state([(0, 0, 10), (5.0, 0, 10)])
    r = np.concatenate([np.linalg.norm(noisy.sample(st)[0].lidar.points_m, axis=1) for _ in range(500)])
    assert r.mean() == pytest.approx(5.0, abs=0.005) and r.std() == pytest.approx(0.03, rel=0.1)


def test_lidar_dropout_rate_and_determinism():
    st = state([(0, 0, 10), (3.0, 0, 10)])
    suite = SensorSuite(mission(2, lidar_dropout=0.2), np.random.default_rng(3))
    missing = np.mean([len(suite.sample(st)[0].lidar.points_m) == 0 for _ in range(2000)])
    assert missing == pytest.approx(0.2, abs=0.03)
    a = SensorSuite(mission(2), np.random.default_rng(9)).sample(st)
    b = SensorSuite(mission(2), np.random.default_rng(9)).sample(st)
    assert [f.to_json() for f in a] == [f.to_json() for f in b]


def test_attitude_estimate_error_rotates_measurements():
    suite = SensorSuite(mission(2, lidar_dropout=0.0, lidar_noise_m=0.0, camera_miss_rate=0.0,
                                camera_noise_bearing_deg=0.0, camera_noise_distance_frac=0.0), np.random.default_rng(4))
    suite.lidar.reflector_radius_m = 0.0
    st = state([(0, 0, 10), (5.0, 0, 10)], payload=(0.0, 0.0, 8.0))
    yaw_err = Rotation.from_euler("z", 3.0, degrees=True).as_quat()      # estimate thinks yaw is 3 deg more
    est = [estimate(np.roll(yaw_err, 1)), estimate([1.0, 0.0, 0.0, 0.0])]
    f = suite.sample(st, est)
    pt = f[0].lidar.points_m[0]
    assert math.degrees(math.atan2(pt[1], pt[0])) == pytest.approx(3.0, abs=1e-6)
    np.testing.assert_allclose(f[1].lidar.points_m[0], [-5.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(f[0].payload.bearing_unit, [0, 0, -1], atol=1e-9)  # yaw leaves 'down' alone


def test_geometric_500_robots_returns_exactly_the_visible_neighbours():
    rng = np.random.default_rng(5)
    n = 500
    pos = np.c_[rng.uniform(0, 60, (n, 2)), rng.uniform(9, 11, n)]
    suite = SensorSuite(mission(n, lidar_dropout=0.0, lidar_range_m=4.0), np.random.default_rng(6))
    frames = suite.sample(state(pos))
    lo, hi = math.sin(math.radians(-7)), math.sin(math.radians(53))
    total = 0
    for i in range(0, n, 25):
        rel = pos - pos[i]
        d = np.linalg.norm(rel, axis=1)
        with np.errstate(invalid="ignore"):
            s = rel[:, 2] / d
        expected = set(np.flatnonzero((d <= 4.0) & (d > 0) & (s >= lo) & (s <= hi)))
        pts = frames[i].lidar.points_m + pos[i]
        owner = np.argmin(np.linalg.norm(pts[:, None, :] - pos[None, :, :], axis=2), axis=1)
        assert set(owner) == expected and len(pts) == 6 * len(expected)
        assert (np.linalg.norm(frames[i].lidar.points_m, axis=1) <= 4.0 + REFLECTOR_RADIUS_M + 0.2).all()
        total += len(expected)
    assert total > 50    # the test saw many neighbours


def test_camera_horizon_range_noise_and_misses():
    m = mission(1, camera_miss_rate=0.0, camera_noise_bearing_deg=0.0, camera_noise_distance_frac=0.0)
    cam = SensorSuite(m, np.random.default_rng(7))
    o = np.array([[0.0, 0.0, 10.0]])
    f = cam.sample(state(o, payload=(0.0, 0.0, 8.0)))[0].payload
    assert f.detected and f.distance_m == pytest.approx(2.0) and np.allclose(f.bearing_unit, [0, 0, -1])
    assert cam.sample(state(o, payload=at_elevation(3.0, 14.0)))[0].payload.detected
    assert not cam.sample(state(o, payload=at_elevation(3.0, 16.0)))[0].payload.detected
    assert not cam.sample(state(o, payload=(30.0, 0.0, 0.0)))[0].payload.detected       # too far
    noisy = SensorSuite(mission(1, camera_miss_rate=0.3, camera_noise_bearing_deg=1.0,
                                camera_noise_distance_frac=0.05), np.random.default_rng(8))
    truth = np.array([1.0, 0.0, -4.0]) / math.sqrt(17.0)
    dets = [noisy.sample(state(o, payload=(1.0, 0.0, 6.0)))[0].payload for _ in range(3000)]
    hit = [d for d in dets if d.detected]
    assert 1 - len(hit) / len(dets) == pytest.approx(0.3, abs=0.03)
    dist = np.array([d.distance_m for d in hit])
    assert dist.mean() == pytest.approx(math.sqrt(17), rel=0.01) and dist.std() == pytest.approx(0.05 * math.sqrt(17), rel=0.1)
    ang = np.degrees(np.arccos(np.clip([d.bearing_unit @ truth for d in hit], -1, 1)))
    assert np.sqrt((ang ** 2).mean()) == pytest.approx(math.sqrt(2) * 1.0, rel=0.1)   # 2-D angular noise
    assert all(not d.detected and math.isnan(d.distance_m) for d in dets if not d.detected)


def test_load_cell_tension_direction_and_release():
    lc = SensorSuite(mission(2, load_cell_noise_n=0.2), np.random.default_rng(10))
    st = state([(1.0, 0.0, 10.0), (-1.0, 0.0, 10.0)], payload=(0.0, 0.0, 8.0), tension=[10.0, 10.0],
               attached=[True, False])
    fr = [lc.sample(st) for _ in range(2000)]
    t0 = np.array([f[0].tension.tension_n for f in fr])
    t1 = np.array([f[1].tension.tension_n for f in fr])
    assert t0.mean() == pytest.approx(10.0, abs=0.02) and t0.std() == pytest.approx(0.2, rel=0.1)
    assert (t1 >= 0).all() and t1.mean() == pytest.approx(0.2 / math.sqrt(2 * math.pi), abs=0.01)
    assert all(f[0].tension.attached and not f[1].tension.attached for f in fr[:10])
    # Direction hook -> payload anchor (top centre of the 0.2 m tall box: z = 8.1).
    hook, anchor = np.array([1.0, 0.0, 9.88]), np.array([0.0, 0.0, 8.1])
    truth = (anchor - hook) / np.linalg.norm(anchor - hook)
    mean_dir = np.mean([f[0].tension.direction_unit for f in fr], axis=0)
    np.testing.assert_allclose(mean_dir / np.linalg.norm(mean_dir), truth, atol=2e-3)
    np.testing.assert_allclose(fr[0][1].tension.direction_unit, [0, 0, -1])


def test_perception_dropout_switch():
    suite = SensorSuite(mission(3), np.random.default_rng(11))
    suite.set_dropout(1, until_t_s=5.0)
    st = state([(0, 0, 10), (2, 0, 10), (0, 2, 10)], t_s=4.0, payload=(1, 1, 8))
    f = suite.sample(st)
    assert f[1].lidar is None and f[1].payload is None and f[1].tension is not None
    assert f[0].lidar is not None and f[0].payload is not None
    f = suite.sample(state([(0, 0, 10), (2, 0, 10), (0, 2, 10)], t_s=5.0, payload=(1, 1, 8)))
    assert f[1].lidar is not None and f[1].payload is not None
    SensorFrame.from_json(f[1].to_json())           # frames survive the wire format
    with pytest.raises(ValueError):
        suite.set_dropout(3, 1.0)


@pytest.fixture
def bullet_world():
    cid = p.connect(p.DIRECT)
    p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
    box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.23, 0.23, 0.12], physicsClientId=cid)
    pos = [(0, 0, 3), (3, 0, 3), (6, 0, 3), (0, 3, 3.5)]
    ids = [p.createMultiBody(1.0, box, basePosition=x, physicsClientId=cid) for x in pos]
    pay = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.15, 0.15, 0.1], physicsClientId=cid)
    p.createMultiBody(1.0, pay, basePosition=(0.5, 0.5, 1.0), physicsClientId=cid)
    yield cid, ids, np.array(pos, dtype=float)
    p.disconnect(cid)


def test_raycast_mode_occlusion_and_robot_only_returns(bullet_world):
    cid, ids, pos = bullet_world
    m = mission(4, mode="raycast", lidar_dropout=0.0, lidar_noise_m=0.01)
    suite = SensorSuite(m, np.random.default_rng(12), bullet=(cid, ids))
    frames = suite.sample(state(pos, t_s=0.0, payload=(0.5, 0.5, 1.0)))
    pts = frames[0].lidar.points_m + pos[0]
    owner = np.argmin(np.linalg.norm(pts[:, None, :] - pos[None, :, :], axis=2), axis=1)
    assert set(owner) == {1, 3}                 # robot 2 hides behind robot 1; no ground, no payload
    assert len(pts) >= 5
    assert (np.linalg.norm(pts - pos[owner], axis=1) < 0.4).all()   # returns lie on the hit robot's box
    # MID360-like 10 Hz: the next 50 Hz call has no scan, the one 0.1 s later has.
    assert suite.sample(state(pos, t_s=0.02))[0].lidar is None
    assert suite.sample(state(pos, t_s=0.1))[0].lidar is not None
    with pytest.raises(ValueError, match="raycast"):
        SensorSuite(m, np.random.default_rng(0)).sample(state(pos))


def test_load_cell_points_at_own_anchor_on_a_wide_slab():
    m = Mission.model_validate(dict(name="t", payload=dict(mass_kg=50.0, size_m=[10.0, 10.0, 0.3]),
                                    robots=dict(count=4, ring_radius_m=3.0), sensors=dict(load_cell_noise_n=0.0)))
    start = np.array(m.robot_start_positions(), dtype=float)
    suite = SensorSuite(m, np.random.default_rng(13), swivel_noise_deg=0.0)
    above = start + [0.0, 0.0, 3.0]                       # each robot right above its anchor
    fr = suite.sample(state(above, payload=(0.0, 0.0, 0.15), tension=[20.0] * 4))
    for f in fr:
        np.testing.assert_allclose(f.tension.direction_unit, [0.0, 0.0, -1.0], atol=1e-6)


def test_raycast_ray_culling_matches_full_scan(bullet_world):
    from sim.sensors.lidar import LidarParams, raycast_scan
    cid, ids, pos = bullet_world
    rot = np.tile(np.eye(3), (4, 1, 1))
    prm = LidarParams(noise_m=0.0, dropout=0.0)
    rng_m = np.full(4, 8.0)
    culled = raycast_scan(cid, ids, pos, rot, rot, rng_m, prm, np.random.default_rng(0), frame=3)
    full = raycast_scan(cid, ids, pos, rot, rot, rng_m, prm, np.random.default_rng(0), frame=3, bound_radius_m=1e3)
    for a, b in zip(culled, full):
        assert len(a) == len(b) > 0
        np.testing.assert_allclose(np.sort(a, axis=0), np.sort(b, axis=0), atol=1e-9)


def test_quaternion_matrix_equals_scipy():
    from scipy.spatial.transform import Rotation
    from sim.sensors.suite import quat_xyzw_to_matrix
    q = np.random.default_rng(30).normal(size=(500, 4)) * 3.0          # not normalised
    np.testing.assert_allclose(quat_xyzw_to_matrix(q), Rotation.from_quat(q).as_matrix(), rtol=0, atol=1e-14)
    np.testing.assert_allclose(quat_xyzw_to_matrix(q[0]), Rotation.from_quat(q[0]).as_matrix(), rtol=0, atol=1e-14)   # one (4,)


def test_derotation_kernel_equals_scipy_with_bad_estimates():
    from scipy.spatial.transform import Rotation
    from sim.sensors.kernels import derotation
    rng = np.random.default_rng(31)
    q_true = rng.normal(size=(50, 4))
    q_est = rng.normal(size=(50, 4))                      # w, x, y, z
    q_est[3] = np.nan
    q_est[7] = 0.0                                        # unusable: taken as perfect de-rotation
    r_true, derot = derotation(q_true, q_est)
    est_xyzw = np.concatenate([q_est[:, 1:], q_est[:, :1]], axis=1)
    est_xyzw[[3, 7]] = q_true[[3, 7]]
    rt = Rotation.from_quat(q_true).as_matrix()
    ref = Rotation.from_quat(est_xyzw).as_matrix() @ np.transpose(rt, (0, 2, 1))
    np.testing.assert_allclose(r_true, rt, rtol=0, atol=1e-14)
    np.testing.assert_allclose(derot, ref, rtol=0, atol=1e-14)
    np.testing.assert_allclose(derot[[3, 7]], np.broadcast_to(np.eye(3), (2, 3, 3)), atol=1e-14)
