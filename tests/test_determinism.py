"""Lockstep determinism of a whole flight: world, autopilots, MAVLink pipes, sensors and flight
stacks. Two `fly()` runs of hover_short with one seed write byte-identical timeseries.csv files
(every recorded position, velocity, reference, virtual node, tension and phase); another seed
gives a different flight (the seed reaches the noise sources), with the same sample times."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from mission.loader import load_mission
from swarmlift.fly import fly

ROOT = Path(__file__).resolve().parent.parent
DURATION_S = 5.0                 # take-off: arming, AUTO.TAKEOFF climb, the cables go taut


def _flight(tmp_path: Path, name: str, seed: int) -> tuple[dict, bytes, list[dict]]:
    m = load_mission(ROOT / "mission" / "hover_short.yaml")
    m = m.model_copy(update={"report": m.report.model_copy(update={"rrd": False, "plots": False})})
    out = tmp_path / name
    s = fly(m, out_dir=out, seed=seed, duration_s=DURATION_S)
    raw = (out / "timeseries.csv").read_bytes()
    with open(out / "timeseries.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return s, raw, rows


def _col(rows, entity: str, col: str) -> np.ndarray:
    return np.array([float(r[col]) for r in rows if r["entity"] == entity])


@pytest.mark.timeout(240)
def test_same_seed_identical_timeseries_other_seed_differs(tmp_path):
    sa, a, rows_a = _flight(tmp_path, "a", seed=7)
    sb, b, rows_b = _flight(tmp_path, "b", seed=7)
    sc, c, rows_c = _flight(tmp_path, "c", seed=8)
    # the flight really happened: the robots left the ground and the records are not trivial
    assert sa["sim_time_s"] == pytest.approx(DURATION_S, abs=0.05) and len(rows_a) > 200
    z1 = _col(rows_a, "robot1", "z_m")
    assert z1.max() > 1.0, z1.max()
    assert {"init", "arming", "takeoff"} <= {r["mode"] for r in rows_a if r["entity"] == "robot1"}
    # same seed: the same bytes
    assert a == b
    assert sa["final_payload_m"] == sb["final_payload_m"] and sa["max_tilt_deg"] == sb["max_tilt_deg"]
    # other seed: same sample grid, different numbers (GNSS/IMU/sensor noise, wind is still)
    assert c != a and sc["seed"] == 8 and sa["seed"] == 7
    assert [r["t_s"] for r in rows_c] == [r["t_s"] for r in rows_a]
    for k in (1, 2, 3):
        za, zc = _col(rows_a, f"robot{k}", "z_m"), _col(rows_c, f"robot{k}", "z_m")
        xa, xc = _col(rows_a, f"robot{k}", "x_m"), _col(rows_c, f"robot{k}", "x_m")
        assert np.max(np.abs(za - zc)) > 1e-4 and np.max(np.abs(xa - xc)) > 1e-4
        # ... yet the same kind of flight: both climbed to about the same height
        assert abs(za.max() - zc.max()) < 0.3
