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
