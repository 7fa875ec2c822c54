"""Campaign machinery: grid expansion, runs.csv, resume, crashes, process pool, Dask, report."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml

from swarmlift.campaign import analysis, grid as G, runner
from swarmlift.campaign.synthetic import synthetic_run

ROOT = Path(__file__).resolve().parents[1]

SMALL_BASE = {
    "name": "small", "duration_s": 20,
    "payload": {"mass_kg": 2.0},
    "robots": {"count": 4, "ring_radius_m": 1.4, "defaults": {"cable_length_m": 2.02}},
    "goals": [{"type": "lift", "altitude_m": 2.0}],
    "success": {"require_delivery": False},
}


def small_grid(repeats=3, methods=("dissipative", "formation", "payload_leader")) -> G.Grid:
    return G.parse_grid({
        "name": "small", "repeats": repeats, "seed": 7, "methods": list(methods), "duration_s": 5,
        "factors": {"load": [{"label": "2kg", "payload_mass_kg": 2.0}, {"label": "3kg", "payload_mass_kg": 3.0}],
                    "cable_uncertainty": [{"label": "U(-0.5,0.5)", "cable_uncertainty_m": 0.5}]},
        "base_mission": SMALL_BASE})


def keys_in(csv_path) -> list[str]:
    return [r["key"] for r in runner.read_rows(csv_path)]


# ------------------------------------------------------------------------------ grid

def test_fig5_grid_has_360_flights_with_common_seeds_and_sane_knobs():
    g = G.load_grid(ROOT / "mission/campaigns/fig5.yaml")
    specs = G.expand(g)
    assert len(specs) == 360 and len({s.key for s in specs}) == 360
    by_cell = {}
    for s in specs:
        by_cell.setdefault((s.factor, s.level, s.repeat), set()).add(s.seed)
    assert all(len(v) == 1 for v in by_cell.values())            # same seed for the 3 methods
    assert len({next(iter(v)) for v in by_cell.values()}) == 120  # distinct per cell and repeat
    from flightstack.control.design import capability_n
    for s in specs:
        m = G.build_mission(s)
        assert m.controller.type == s.method and m.robot_count == 10 and m.seed == s.seed
        L = np.array([m.robot_truth(k).cable_length_m for k in range(1, 11)])       # the world's cords
        told = m.robot_view(1)            # what a robot is told: the base's nominal values only
        assert all(told.robot(k).cable_length_m == 2.02 and told.robot(k).thrust_scale == 1.0 for k in range(1, 11))
        assert told.payload.mass_kg == 5.0 and not told.has_truth
        if s.level == "U(-1.01,1.01)":
            assert np.all(np.abs(L - 2.02) <= 1.01 + 1e-9) and L.std() > 0.2
            starts = m.robot_start_positions()
            assert np.all(np.hypot(starts[:, 0], starts[:, 1]) <= L * 0.85 + 1e-3)   # no stretched cable at start
        elif s.factor != "cable_uncertainty" or s.level == "0":
            assert np.allclose(L, 2.02)
        if s.level == "U(11,19)":
            cap = np.array([capability_n(m.world_truth(), k) for k in range(1, 11)])
            assert cap.min() >= 11 - 1e-3 and cap.max() <= 19 + 1e-3 and cap.std() > 1.0
        if s.level == "0.5m":
            assert m.robot(3).perception_range_m == 0.5 and m.sensors.lidar_range_m == 0.5
        if s.level == "8kg":
            assert m.world_truth().payload.mass_kg == 8.0 and m.payload.mass_kg == 5.0


def test_faults_grid_draws_one_fault_per_flight():
    g = G.load_grid(ROOT / "mission/campaigns/faults.yaml")
    specs = G.expand(g)
    fails = [G.build_mission(s) for s in specs if s.level == "robot_failure"]
    assert len(fails) == g.repeats and all(len(m.events) == 1 and m.events[0].type == "motor_failure" for m in fails)
    assert len({(m.events[0].robot, m.events[0].t_s) for m in fails}) > 3      # drawn per seed
    masses = [G.build_mission(s).world_truth().payload.mass_kg for s in specs if s.level == "payload_25pct"]
    assert min(masses) >= 0.75 * 5.0 and max(masses) <= 1.25 * 5.0 and np.std(masses) > 0.2


def test_bad_grid_gets_a_clear_error(tmp_path):
    with pytest.raises(G.GridError, match="unknown method"):
        G.parse_grid({"methods": ["magic"], "factors": {"a": [{"label": "x"}]}, "base_mission": SMALL_BASE})
    with pytest.raises(G.GridError, match="unknown knobs"):
        G.parse_grid({"factors": {"a": [{"label": "x", "wind": 3}]}, "base_mission": SMALL_BASE})
    with pytest.raises(G.GridError, match="base_mission is not a valid mission"):
        G.parse_grid({"factors": {"a": [{"label": "x"}]}, "base_mission": {"name": "x"}})


# ------------------------------------------------------------------------------ running

def test_reduced_campaign_writes_csv_table_and_plots(tmp_path):
    specs = G.expand(small_grid())
    st = runner.run_campaign(specs, tmp_path / "runs.csv", run_fn=synthetic_run, workers=0, progress=False)
    assert st == {"total": 27, "skipped": 0, "ran": 27, "failed": 0}
    rows = runner.read_rows(tmp_path / "runs.csv")
    assert len(rows) == 27 and set(runner.COLUMNS) <= set(rows[0])
    assert {r["method"] for r in rows} == {"dissipative", "formation", "payload_leader"}
    assert all(float(r["tracking_error_median_m"]) > 0 for r in rows)
    rep = analysis.write_report(tmp_path / "runs.csv", tmp_path)
    text = (tmp_path / "results.md").read_text()
    assert "| load | 2kg |" in text and "| cable_uncertainty | U(-0.5,0.5) |" in text
    # the synthetic errors have medians 1, 2, 3 m: ratios about 1/2 and 1/3
    r = rep["ratios"]["load"]
    assert 0.3 < r["formation"] < 0.8 and 0.2 < r["payload_leader"] < 0.5
    assert "0.219" in text                          # the paper's load ratio printed beside ours
    for p in rep["plots"]:
        assert Path(p).stat().st_size > 5000
    assert {Path(p).name for p in rep["plots"]} == {"fig5_load.png", "fig5_cable_uncertainty.png", "fig5.png"}


class Counting:
    """Counts calls; raises KeyboardInterrupt on call number `stop_at` (1-based)."""

    def __init__(self, stop_at=None):
        self.calls, self.stop_at = [], stop_at

    def __call__(self, spec):
        if self.stop_at is not None and len(self.calls) + 1 == self.stop_at:
            raise KeyboardInterrupt
        self.calls.append(spec.key)
        return synthetic_run(spec)


def test_interrupted_campaign_resumes_without_repeating_runs(tmp_path):
    specs = G.expand(small_grid())
    first = Counting(stop_at=11)
    with pytest.raises(KeyboardInterrupt):
        runner.run_campaign(specs, tmp_path / "runs.csv", run_fn=first, workers=0, progress=False)
    assert len(first.calls) == 10 and keys_in(tmp_path / "runs.csv") == first.calls
    second = Counting()
    st = runner.run_campaign(specs, tmp_path / "runs.csv", run_fn=second, workers=0, progress=False)
    assert st["skipped"] == 10 and st["ran"] == 17 and len(second.calls) == 17
    assert not set(first.calls) & set(second.calls)
    assert sorted(keys_in(tmp_path / "runs.csv")) == sorted(s.key for s in specs)
    third = Counting()
    runner.run_campaign(specs, tmp_path / "runs.csv", run_fn=third, workers=0, progress=False)
    assert third.calls == []


def test_torn_last_line_is_dropped_and_rerun(tmp_path):
    specs = G.expand(small_grid(repeats=1))
    p = tmp_path / "runs.csv"
    runner.run_campaign(specs[:3], p, run_fn=synthetic_run, workers=0, progress=False)
    data = p.read_bytes()
    p.write_bytes(data[:-25])                       # killed in the middle of writing row 3
    assert len(runner.read_rows(p)) == 2
    c = Counting()
    runner.run_campaign(specs[:4], p, run_fn=c, workers=0, progress=False)
    assert len(c.calls) == 2
    assert sorted(keys_in(p)) == sorted(s.key for s in specs[:4])


def test_crashed_run_is_recorded_and_campaign_goes_on(tmp_path):
    from swarmlift.campaign.synthetic import crashing_run
    specs = G.expand(small_grid())
    st = runner.run_campaign(specs, tmp_path / "runs.csv", run_fn=crashing_run, workers=0, progress=False)
    rows = runner.read_rows(tmp_path / "runs.csv")
    bad = [r for r in rows if r["error"]]
    assert st["failed"] == 9 and len(bad) == 9 and len(rows) == 27
    assert all(r["repeat"] == "1" and "simulated crash" in r["error"] and r["success"] == "False" for r in bad)
    text = analysis.markdown_table(rows)
    assert "Crashed runs (9)" in text
    # --retry-failed flies exactly the crashed ones again
    c = Counting()
    runner.run_campaign(specs, tmp_path / "runs.csv", run_fn=c, workers=0, progress=False, retry_failed=True)
    assert sorted(c.calls) == sorted(r["key"] for r in bad)
    assert not [r for r in analysis.latest_rows(runner.read_rows(tmp_path / "runs.csv")) if r["error"]]


def test_process_pool_survives_a_dying_worker(tmp_path, monkeypatch):
    from swarmlift.campaign.synthetic import dying_run
    specs = G.expand(small_grid(repeats=1, methods=("dissipative", "formation")))
    monkeypatch.setenv("SWARMLIFT_TEST_DIE_KEY", specs[2].key)
    st = runner.run_campaign(specs, tmp_path / "runs.csv", run_fn=dying_run, workers=2, progress=False)
    rows = {r["key"]: r for r in runner.read_rows(tmp_path / "runs.csv")}
    assert len(rows) == len(specs) == 6 and st["failed"] == 1
    assert "worker process died" in rows[specs[2].key]["error"]
    assert all(not r["error"] and float(r["tracking_error_median_m"]) > 0 for k, r in rows.items() if k != specs[2].key)


def test_dask_cluster_runs_the_same_campaign(tmp_path):
    from distributed import LocalCluster
    specs = G.expand(small_grid(repeats=1))
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        st = runner.run_campaign(specs[:5], tmp_path / "runs.csv", run_fn=synthetic_run,
                                 dask_address=cluster.scheduler_address, progress=False)
        assert st["ran"] == 5
        st = runner.run_campaign(specs, tmp_path / "runs.csv", run_fn=synthetic_run,
                                 dask_address=cluster.scheduler_address, progress=False)
    assert st == {"total": 9, "skipped": 5, "ran": 4, "failed": 0}
    local = tmp_path / "local.csv"
    runner.run_campaign(specs, local, run_fn=synthetic_run, workers=0, progress=False)
    a = {r["key"]: r["tracking_error_median_m"] for r in runner.read_rows(tmp_path / "runs.csv")}
    b = {r["key"]: r["tracking_error_median_m"] for r in runner.read_rows(local)}
    assert a == b                                   # same numbers wherever a run is flown


def test_cli_dry_run_and_fault_report(tmp_path):
    from swarmlift.cli import main
    gpath = tmp_path / "g.yaml"
    gpath.write_text(yaml.safe_dump({"name": "f", "kind": "faults", "repeats": 6, "methods": ["dissipative"],
                                     "factors": {"fault": [{"label": "a"}, {"label": "b"}]},
                                     "base_mission": SMALL_BASE}))
    rc = main(["campaign", str(gpath), "--out", str(tmp_path / "o"), "--workers", "0", "--no-progress",
               "--run-fn", "swarmlift.campaign.synthetic:synthetic_run"])
    assert rc == 0
    rows = runner.read_rows(tmp_path / "o/runs.csv")
    k = sum(r["success"] == "True" for r in rows)
    text = (tmp_path / "o/results.md").read_text()
    lo, hi = analysis.wilson_interval(k, 12)
    assert f"| dissipative | **all cases** | 12 | {k} |" in text and f"{100 * lo:.1f}-{100 * hi:.1f} %" in text


def test_wilson_interval_values():
    lo, hi = analysis.wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(1.96 ** 2 / (10 + 1.96 ** 2), rel=1e-9)
    lo, hi = analysis.wilson_interval(94, 100)
    assert lo == pytest.approx(0.8752, abs=2e-3) and hi == pytest.approx(0.9722, abs=2e-3)
    lo, hi = analysis.wilson_interval(50, 100)
    assert lo == pytest.approx(1 - hi) and 0.40 < lo < 0.41


def test_real_flights_in_a_tiny_campaign(tmp_path):
    """One real lockstep flight (3 robots, 12 s, payload leader) through the default run function."""
    pytest.importorskip("flightstack.agent")
    base = dict(SMALL_BASE, robots={"count": 3, "ring_radius_m": 1.2, "defaults": {"cable_length_m": 2.02}},
                payload={"mass_kg": 1.5, "size_m": [0.25, 0.25, 0.15]},
                controller={"transport_start_s": 6.0},
                report={"rate_hz": 10.0, "rrd": False, "plots": False})
    g = G.parse_grid({"name": "real", "repeats": 1, "seed": 3, "methods": ["payload_leader"],
                      "duration_s": 12, "factors": {"load": [{"label": "1.5kg", "payload_mass_kg": 1.5}]},
                      "base_mission": base})
    specs = G.expand(g, out_root=tmp_path)
    st = runner.run_campaign(specs, tmp_path / "runs.csv", workers=0, progress=False)
    rows = runner.read_rows(tmp_path / "runs.csv")
    assert st["ran"] == 1 and len(rows) == 1
    for r in rows:
        assert r["error"] == "", r["error"]
        assert 0.0 <= float(r["tracking_error_median_m"]) < 3.0
        assert float(r["sim_s"]) > 11.0
        assert (Path(r["out_dir"]) / "summary.json").is_file()


def test_resume_keeps_an_older_files_columns(tmp_path):
    """A runs.csv written before a column was added is appended to with its own header."""
    old = [c for c in runner.COLUMNS if c != "robots_down"]
    p = tmp_path / "runs.csv"
    with open(p, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=old)
        w.writeheader()
        w.writerow({c: ("a/b/c/0" if c == "key" else "1") for c in old})
    sink = runner.CsvSink(p)
    sink.write({"key": "a/b/c/1", "tracking_error_median_m": 0.5, "robots_down": 2})
    sink.close()
    rows = runner.read_rows(p)
    assert [r["key"] for r in rows] == ["a/b/c/0", "a/b/c/1"]
    assert rows[1]["tracking_error_median_m"] == "0.5" and "robots_down" not in rows[1]


def test_uncertain_cables_get_a_start_layout_that_fits():
    """Every cable starts slack (robot within 0.85 L of the payload horizontally), the pulled-in
    robots are spread out (no pair closer than 0.8 m over ten seeds of U(-1.01, 1.01); moving
    each robot straight in along its own bearing gave pairs 0.69 m apart), and equal cables keep
    the base ring untouched."""
    grid = G.load_grid(Path(__file__).parent.parent / "mission" / "campaigns" / "fig5.yaml")
    specs = G.expand(grid)
    worst = []
    for s in [s for s in specs if s.factor == "cable_uncertainty" and s.method == "dissipative"]:
        m = G.build_mission(s)
        p = m.robot_start_positions()
        length = np.array([m.robot_truth(k).cable_length_m for k in range(1, m.robot_count + 1)])
        r = np.hypot(p[:, 0] - m.payload.start_m[0], p[:, 1] - m.payload.start_m[1])
        assert np.all(r <= 0.85 * length + 1e-3), (s.key, r, length)
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(len(p)) * 1e9
        if s.level == "0":
            assert all(m.robot(k).start_m is None for k in range(1, m.robot_count + 1))
        else:
            worst.append(d.min())
    assert len(worst) == 20 and min(worst) >= 0.8 and np.median(worst) >= 0.98, np.round(worst, 2)


def test_report_lists_cells_in_grid_order_whatever_order_they_were_flown():
    rows = [{"factor": "b", "level": "2"}, {"factor": "a", "level": "1"}, {"factor": "x", "level": "?"},
            {"factor": "b", "level": "1"}]
    got = analysis.in_grid_order(rows, [("a", "1"), ("b", "1"), ("b", "2")])
    assert [(r["factor"], r["level"]) for r in got] == [("a", "1"), ("b", "1"), ("b", "2"), ("x", "?")]
    assert analysis.in_grid_order(rows, None) == rows
