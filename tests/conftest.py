"""Suite-wide options. Tests marked `slow` (long closed-loop flights) are skipped unless they
are selected with `-m slow` (or any -m expression naming slow) or SWARMLIFT_SLOW=1, so the
README/CI test command stays within its time budget."""
from __future__ import annotations

import os

import pytest


def pytest_collection_modifyitems(config, items):
    if "slow" in (config.getoption("-m") or "") or os.environ.get("SWARMLIFT_SLOW") == "1":
        return
    skip = pytest.mark.skip(reason="long flight: run with `pytest -m slow` or SWARMLIFT_SLOW=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
