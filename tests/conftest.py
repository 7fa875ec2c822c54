"""Suite-wide options. Tests marked `slow` (long closed-loop flights) are skipped unless they
are selected with `-m slow` (or any -m expression naming slow) or SWARMLIFT_SLOW=1, so the
README/CI test command stays within its time budget."""
from __future__ import annotations

import os

import pytest

from signal_hygiene import signals_left_as_found  # noqa: F401  (autouse, every test)


def pytest_collection_modifyitems(config, items):
    if "slow" in (config.getoption("-m") or "") or os.environ.get("SWARMLIFT_SLOW") == "1":
        return
    skip = pytest.mark.skip(reason="long flight: run with `pytest -m slow` or SWARMLIFT_SLOW=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session", autouse=True)
def numba_kernels_compiled():
    """Compile (or load from cache) every numba kernel once, before any test runs: a fresh
    checkout would otherwise compile them inside the first real-time test's simulator process
    (~10-30 s of stall while MAVLink clients wait for acks with timeouts). One 1 s lockstep
    flight of a small mission touches the world, autopilot, MAVLink codec, sensor and
    perception kernels."""
    from mission import MISSION_DIR
    from mission.loader import load_mission
    from swarmlift.fly import fly
    fly(load_mission(MISSION_DIR / "hover_short.yaml"), out_dir=None, progress=False, duration_s=1.0)
    yield

