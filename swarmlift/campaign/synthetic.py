"""Stand-in run functions: no physics, deterministic numbers from the run's seed. They exercise
the campaign machinery (tests, `swarmlift campaign --run-fn swarmlift.campaign.synthetic:synthetic_run`
for a dry run of a grid) and must never be mistaken for results."""
from __future__ import annotations

import os

import numpy as np

from swarmlift.campaign.grid import RunSpec

_SCALE = {"dissipative_paper": 1.2, "dissipative": 1.0, "formation": 2.0, "payload_leader": 3.0}
_OTHER_SCALE = 1.5         # ablation variants (any other method name)


def synthetic_run(spec: RunSpec) -> dict:
    """Lognormal fake error whose median is 1.2, 1, 2, 3 m for the four methods (1.5 m for any other)."""
    rng = np.random.default_rng(spec.seed)
    e = float(_SCALE.get(spec.method, _OTHER_SCALE) * np.exp(0.3 * rng.standard_normal()))
    return {"tracking_error_carry_median_m": e, "tracking_error_carry_p95_m": 1.5 * e,
            "tracking_error_carry_max_m": 2 * e, "thrust_saturated_fraction": 0.0, "neighbours_seen_mean": 2.0,
            "success": e < 2.5, "sim_s": spec.duration_s}


def crashing_run(spec: RunSpec) -> dict:
    """Raises for repeat 1 (a crashed flight), otherwise like synthetic_run."""
    if spec.repeat == 1:
        raise RuntimeError(f"simulated crash in {spec.key}")
    return synthetic_run(spec)


def dying_run(spec: RunSpec) -> dict:
    """Kills its own worker process for the key in $SWARMLIFT_TEST_DIE_KEY (a segfaulting flight)."""
    if spec.key == os.environ.get("SWARMLIFT_TEST_DIE_KEY"):
        os._exit(3)
    return synthetic_run(spec)
