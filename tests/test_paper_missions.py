"""Closed-loop flights of the shipped missions with every real part (World, autopilots, MAVLink
endpoints, pymavlink links, sensors, agents): success criteria, the report files read back
against the summary, and the paper's effects (determinism: tests/test_determinism.py). Long flights are `slow`."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from mission import MISSION_DIR
from mission.loader import load_mission
from swarmlift.fly import fly
from swarmlift.report.rrd import read_scalars

G = 9.81


def _fly(name, tmp_path_factory=None, **kw):
    m = load_mission(MISSION_DIR / f"{name}.yaml")
    out = tmp_path_factory.mktemp(name) / "run" if tmp_path_factory is not None else None
    return m, fly(m, out, **kw)


def _csv(out: Path):
    with open(out / "timeseries.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _series(rows, entity, col):
    r = [x for x in rows if x["entity"] == entity]
    return (np.array([float(x["t_s"]) for x in r]),
            np.array([float(x[col]) if x[col] != "" else np.nan for x in r]))


@pytest.fixture(scope="module")
def hover(tmp_path_factory):
    return _fly("hover_short", tmp_path_factory)


def test_hover_short_succeeds(hover):
    m, s = hover
    assert s["success"], s["failed_criteria"]
    assert s["max_payload_altitude_m"] >= 1.5 and not s["payload_dropped"] and s["collisions"] == 0
    assert s["tension_balance"] < 1.3
    assert s["tracking_error_m"]["p95"] < 0.5
    assert all(r["taut_fraction"] > 0.9 for r in s["robots"])
    assert s["min_separation_m"] > 1.0 and s["max_tilt_deg"] < 30.0


def test_hover_report_files_agree_with_summary(hover):
    m, s = hover
    out = Path(s["out_dir"])
    assert json.loads((out / "summary.json").read_text())["tension_n"] == s["tension_n"]
    rows = _csv(out)
    t, z = _series(rows, "payload", "z_m")
    assert 1.0 / np.median(np.diff(t)) >= 10.0 and len(t) == s["samples"]
    assert z.max() == pytest.approx(s["max_payload_altitude_m"], abs=1e-3)
    _, x = _series(rows, "robot1", "node_x_m")
    assert np.isfinite(x).mean() > 0.5           # the agents report their virtual nodes
    # while the payload hangs still, the cables' vertical components carry its weight
    pay = np.stack([_series(rows, "payload", c)[1] for c in ("x_m", "y_m", "z_m")], axis=1)
    hold = (t > 17.0) & (t < 21.0)
    up = np.zeros(len(t))
    for k in (1, 2, 3):
        r = np.stack([_series(rows, f"robot{k}", c)[1] for c in ("x_m", "y_m", "z_m")], axis=1)
        d = r - pay
        up += _series(rows, f"robot{k}", "tension_n")[1] * d[:, 2] / np.linalg.norm(d, axis=1)
    assert hold.sum() > 30 and up[hold].mean() == pytest.approx(m.payload.mass_kg * G, rel=0.1)
    _, ten = read_scalars(out / "telemetry.rrd", "plots/tension")
    assert ten.shape == (s["samples"], 3)
    _, ct = _series(rows, "robot2", "tension_n")
    assert ten[:, 1] == pytest.approx(ct, abs=1e-3)


@pytest.mark.slow
def test_carry_short_delivers(tmp_path_factory):
    m, s = _fly("carry_short", tmp_path_factory)
    assert s["success"], s["failed_criteria"]
    assert s["delivered"] and s["delivery_error_m"] < m.success.delivery_tolerance_m
    assert s["tracking_error_m"]["p95"] < 1.5


@pytest.mark.slow
def test_heterogeneous_capacity_counterweighted_robots_carry_less(tmp_path_factory):
    _, s = _fly("heterogeneous_capacity", tmp_path_factory)
    t = {k: s["tension_n"][str(k)]["mean"] for k in (1, 2, 3, 4)}
    assert max(t[2], t[3]) < min(t[1], t[4]), t
    assert not s["payload_dropped"]


@pytest.mark.slow
def test_unplug_and_play_release_and_rebalance(tmp_path_factory):
    """Robot 2 lets go at 40 s: its tension falls to zero at once, the other three take over its
    share and settle into a balanced split (the paper: ~13 s later)."""
    m, s = _fly("unplug_and_play", tmp_path_factory)
    rel = [e for e in s["events"] if e["type"] in ("release", "gripper_open") and e.get("robot") == 2]
    assert rel and rel[0]["t_s"] == pytest.approx(40.0) and rel[-1]["t_s"] < 41.0
    rows = _csv(Path(s["out_dir"]))
    t, t2 = _series(rows, "robot2", "tension_n")
    before, late = (t > 30) & (t < 40), (t > 53) & (t < 60)
    assert t2[before].mean() > 3.0                        # robot 2 was carrying
    assert np.all(t2[t > 41.0] < 0.5)                     # and then nothing
    others = [_series(rows, f"robot{k}", "tension_n")[1] for k in (1, 3, 4)]
    b = np.array([x[before].mean() for x in others])
    a = np.array([x[late].mean() for x in others])
    assert a.sum() > b.sum() + 0.5 * t2[before].mean()    # the other three took over its share
    assert a.max() / a.min() < 1.6                        # and split it evenly
    assert not s["payload_dropped"] and s["delivered"]


@pytest.mark.slow
def test_uncertain_cables_stay_taut(tmp_path_factory):
    _, s = _fly("uncertain_cables", tmp_path_factory)
    assert all(r["taut_fraction"] > 0.9 for r in s["robots"]), [r["taut_fraction"] for r in s["robots"]]
    assert not s["payload_dropped"]


@pytest.mark.slow
def test_five_robots_terrace(tmp_path_factory):
    _, s = _fly("five_robots_terrace", tmp_path_factory)
    assert s["success"], s["failed_criteria"]


@pytest.mark.slow
def test_limited_vision_flies(tmp_path_factory):
    """Measured 2026-12-13 after the rest-length fix (design.py, CONTROL.md ambiguity 15): success,
    delivery 0.15 m, tracking median 0.10 / p95 0.43 m, 0 collisions (before: 533, 5 robots down)."""
    _, s = _fly("limited_vision", tmp_path_factory)
    assert not s["payload_dropped"] and s["max_payload_altitude_m"] > 4.0
    assert s["success"], s["failed_criteria"]


@pytest.mark.slow
def test_swarm_500_runs_a_few_seconds(tmp_path_factory):
    _, s = _fly("swarm_500", tmp_path_factory, duration_s=3.0)
    assert s["robot_count"] == 500 and s["sim_time_s"] == pytest.approx(3.0, abs=0.05)
    out = Path(s["out_dir"])
    assert (out / "telemetry.rrd").stat().st_size > 0 and (out / "timeseries.csv").is_file()
