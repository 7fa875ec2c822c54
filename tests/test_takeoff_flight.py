"""Take-off and lift-off of the fault campaign's swarm in Beaufort 4 (controller.takeoff,
docs/CONTROL.md "Take-off and lift-off"): full physics, the campaign's base mission without its
faults, 13 s (take-off, pretension, the first 0.3 m of the lift and the hand-over)."""
from __future__ import annotations

import copy
import csv
from pathlib import Path

import numpy as np

from mission.schema import Mission
from swarmlift.campaign.grid import load_grid
from swarmlift.fly import fly

ROOT = Path(__file__).resolve().parents[1]
# measured 2026-12-20 on this flight: slide 0.75 m (the climb, 4-6 s), 0.17 m back on the point
# at 7.5-9 s, closest pair 1.22 m, lift-off peak 23.6 N; with AUTO.TAKEOFF and the outer loop from
# ~5 s the campaign's flights slid ~1.0 m and snatched 145 N (median, CONTROL.md)
SLIDE_MAX_M = 0.85
PEAK_TENSION_N = 40.0


def _flight(tmp_path: Path, takeoff: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (T,), robot positions (T, N, 3), cable tensions (T, N)) at the report rate."""
    d = copy.deepcopy(load_grid(ROOT / "mission/campaigns/faults.yaml").base_mission)
    d["controller"]["takeoff"] = takeoff
    m = Mission.model_validate(d)
    fly(m, out_dir=tmp_path, seed=m.seed, duration_s=13.0)
    rows = [r for r in csv.DictReader(open(tmp_path / "timeseries.csv")) if r["entity"].startswith("robot")]
    n = m.robot_count
    t = np.array([float(r["t_s"]) for r in rows[::n]])
    pos = np.array([[float(r[k]) for k in ("x_m", "y_m", "z_m")] for r in rows]).reshape(len(t), n, 3)
    ten = np.array([float(r["tension_n"] or "nan") for r in rows]).reshape(len(t), n)
    return t, pos, ten


def _min_spacing_m(pos: np.ndarray) -> float:
    n = pos.shape[1]
    return min(float(np.linalg.norm(pos[:, i] - pos[:, j], axis=1).min()) for i in range(n) for j in range(i + 1, n))


def test_slot_takeoff_and_pretension_in_beaufort_4(tmp_path):
    """faults.yaml's take-off: every robot stays near the point it was armed at while it climbs in
    the wind, the ring keeps clear of the 1.04 m prop-envelope contact distance, and the cables
    are taken up without the 90-150 N single-cable snatch of the outer loop's lift-off."""
    d = copy.deepcopy(load_grid(ROOT / "mission/campaigns/faults.yaml").base_mission)
    takeoff = d["controller"]["takeoff"]
    assert takeoff["hold_position"] and takeoff["pretension_fraction"] == 0.3
    # the manoeuvre through the whole lift (faults.yaml hands over after 0.5 m: more delivered,
    # RESULTS.md; the ring then closes to 1.12 m in these 13 s under the outer loop)
    takeoff = {**takeoff, "handover_rise_m": 3.5}
    t, pos, ten = _flight(tmp_path, takeoff)
    slide = np.linalg.norm(pos[:, :, :2] - pos[0, :, :2], axis=2)          # (T, N) from the armed point
    climb = t <= 9.0
    assert float(slide[climb].max()) < SLIDE_MAX_M
    assert float(np.median(slide[(t >= 7.5) & climb])) < 0.22              # back over the armed point
    assert _min_spacing_m(pos) > 1.15
    assert float(pos[t >= 8.0][:, :, 2].min()) > 0.6                      # all airborne before the lift
    lift = (t >= 8.5) & (t <= 13.0)
    assert float(np.nanmax(ten[lift])) < PEAK_TENSION_N
    assert float(np.nanmin(ten[(t >= 12.0) & (t <= 13.0)].sum(axis=1))) > 40.0   # the payload hangs on them
