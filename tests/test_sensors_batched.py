"""The sensor suite's batched shortcuts against the plain per-sensor paths they replace."""
import math

import numpy as np
from scipy.spatial import cKDTree

from sim.sensors.kernels import filter_pairs, visible_pairs_all


def test_all_pairs_loop_equals_kdtree_then_filter():
    rng = np.random.default_rng(11)
    lo, hi = math.sin(math.radians(-7.0)), math.sin(math.radians(53.0))
    seen = filtered = 0
    for trial in range(300):
        n = int(rng.integers(2, 49))
        pos = np.c_[rng.uniform(0, 12, (n, 2)), rng.uniform(8, 12, n)]
        if trial % 10 == 0:
            pos[1] = pos[0]                                   # coincident robots (below min range)
        tilt = rng.normal(0, 0.2, (n, 3)) + [0, 0, 1]
        body_z = tilt / np.linalg.norm(tilt, axis=1)[:, None]
        range_m = rng.choice([0.5, 4.0, 8.0], n)
        pairs = cKDTree(pos).query_pairs(float(range_m.max()), output_type="ndarray").astype(np.int64)
        ref = filter_pairs(pairs, pos, body_z, range_m, 0.1, lo, hi)
        got = visible_pairs_all(pos, body_z, range_m, 0.1, lo, hi)
        for a, b in zip(got, ref):
            assert a.shape == b.shape and a.tobytes() == b.tobytes()
        seen += len(ref[0])
        filtered += 2 * len(pairs) - len(ref[0])
    assert seen > 3000 and filtered > 1000    # many visible pairs compared, many cut by FOV, range


def test_batched_camera_and_load_cells_equal_the_per_sensor_models():
    """SensorSuite's fused camera + load-cell step against camera.detect_payload then
    load_cell.read_load_cells with the same generator: bit-identical outputs, same stream left."""
    from sim.sensors import SensorSuite
    from sim.sensors.camera import detect_payload
    from sim.sensors.load_cell import read_load_cells
    from sim.sensors.kernels import derotation
    from test_sensors import mission, state
    rng = np.random.default_rng(4)
    n_det = n_rel = 0
    for trial in range(40):
        n = int(rng.integers(1, 30))
        suite = SensorSuite(mission(n, camera_miss_rate=0.2), np.random.default_rng(0))
        pos = np.c_[rng.uniform(-15, 15, (n, 2)), rng.uniform(0.5, 12, n)]
        q = rng.normal(0, [0.3, 0.3, 0.3, 1.0], (n, 4))
        q_est = q + rng.normal(0, 0.01, (n, 4))
        st = state(pos, quat_xyzw=q, payload=(0.0, 0.0, rng.uniform(0, 8)), tension=rng.uniform(-1, 30, n),
                   attached=rng.random(n) < 0.8)
        r_true, derot = derotation(q / np.linalg.norm(q, axis=1)[:, None], q_est[:, [3, 0, 1, 2]])
        body_z = r_true[:, :, 2]
        anchor = st.payload_pos_m + np.zeros((n, 3))
        a, b = np.random.default_rng(trial), np.random.default_rng(trial)
        det, bearing, dist = detect_payload(pos, body_z, derot, st.payload_pos_m, suite.camera, a)
        ten, cdir, att = read_load_cells(st.hook_pos_m, anchor, st.tension_n, st.attached, derot, suite.load_cell, a)
        got = suite._camera_and_load_cells(pos, body_z, derot, st.payload_pos_m, anchor, st, b)
        for x, y in zip(got, (det, bearing, dist, ten, cdir, att)):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
        assert a.random() == b.random()
        n_det += int(det.sum())
        n_rel += int((~att).sum())
    assert n_det > 100 and n_rel > 20          # detections and released cables were compared


def test_single_quaternion_matrix_equals_the_batched_one():
    from sim.sensors.suite import quat_xyzw_to_matrix
    rng = np.random.default_rng(8)
    qs = rng.normal(size=(3000, 4)) * rng.uniform(0.5, 2.0, (3000, 1))
    batched = quat_xyzw_to_matrix(qs)
    for q, m in zip(qs, batched):
        assert quat_xyzw_to_matrix(q).tobytes() == m.tobytes()
    assert abs(np.linalg.det(batched[0]) - 1.0) < 1e-12
