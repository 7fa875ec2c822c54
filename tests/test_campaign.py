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

def test_fig5_grid_has_its_factors_cells_and_common_seeds_and_binding_knobs():
    g = G.load_grid(ROOT / "mission/campaigns/fig5.yaml")
    assert {"cable_uncertainty", "capability", "load", "perception"} <= set(g.factors)
    levels = {f: [lv["label"] for lv in lvs] for f, lvs in g.factors.items()}
    assert levels["perception"] == ["1.5m", "2.5m", "8m"] and levels["capability"][-1] == "U(11,19)"
    specs = G.expand(g)
    n_levels = sum(len(v) for v in levels.values())
    assert len(specs) == n_levels * len(g.methods) * g.repeats == len({s.key for s in specs})
    by_cell = {}
    for s in specs:
        by_cell.setdefault((s.factor, s.level, s.repeat), set()).add(s.seed)
    assert all(len(v) == 1 for v in by_cell.values())                        # same seed for every method
    assert len({next(iter(v)) for v in by_cell.values()}) == n_levels * g.repeats   # distinct per cell and repeat
    from flightstack.control.design import capability_n
    for s in specs:
        m = G.build_mission(s)
        assert m.controller.type == s.method and m.robot_count == 10 and m.seed == s.seed
        L = np.array([m.robot_truth(k).cable_length_m for k in range(1, 11)])       # the world's cords
        told = m.robot_view(1)            # what a robot is told: the base's nominal values only
        assert all(told.robot(k).cable_length_m == 2.02 and told.robot(k).thrust_scale == 1.0 for k in range(1, 11))
        assert told.payload.mass_kg == (6.0 if s.factor == "capability" else 5.0) and not told.has_truth
        if s.level == "U(-1.01,1.01)":
            assert np.all(np.abs(L - 2.02) <= 1.01 + 1e-9) and L.std() > 0.2
            starts = m.robot_start_positions()
            assert np.all(np.hypot(starts[:, 0], starts[:, 1]) <= L * 0.85 + 1e-3)   # no stretched cable at start
        elif s.factor != "cable_uncertainty" or s.level == "0":
            assert np.allclose(L, 2.02)
            p = m.robot_start_positions()                 # the base ring: clear of two 0.52 m prop envelopes
            d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(10) * 1e9
            assert d.min() == pytest.approx(2 * 1.9 * np.sin(np.pi / 10), abs=1e-6) and d.min() > 1.04 + 0.1
        if s.level == "U(11,19)":
            cap = np.array([capability_n(m.world_truth(), k) for k in range(1, 11)])
            assert cap.min() >= 11 - 1e-3 and cap.max() <= 19 + 1e-3 and cap.std() > 1.0
            # a hard cap: full throttle carries exactly C beyond the robot's own weight
            c = m.controller
            t_max = np.array([c.vehicle_max_thrust_n * m.robot_truth(k).thrust_scale for k in range(1, 11)])
            assert t_max == pytest.approx(cap + c.vehicle_mass_kg * m.world.gravity_m_s2, abs=1e-3)
        if s.level == "1.5m":
            assert m.robot(3).perception_range_m == 1.5 and m.sensors.lidar_range_m == 1.5
        if s.level == "7kg":
            assert m.world_truth().payload.mass_kg == 7.0 and m.payload.mass_kg == 5.0
            assert capability_n(m.world_truth(), 1) <= 19 + 1e-3
        if s.factor == "wind":
            assert m.world.wind.beaufort == 4 and len(m.world.wind.gusts) == 2
        else:
            assert m.world.wind.speed_m_s == 0.0 and not m.world.wind.gusts


def test_quick_grid_is_a_subset_of_the_full_grid():
    """Same base, same labels: every quick flight is the full grid's flight of the same key."""
    full = {s.key: s for s in G.expand(G.load_grid(ROOT / "mission/campaigns/fig5.yaml"))}
    quick = G.expand(G.load_grid(ROOT / "mission/campaigns/fig5_quick.yaml"))
    assert len(quick) >= 27 and {s.factor for s in quick} == {s.factor for s in full.values()}
    for s in quick:
        f = full[s.key]
        assert s.seed == f.seed and dict(s.mission, name="") == dict(f.mission, name="")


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
    assert all(float(r["tracking_error_carry_median_m"]) > 0 for r in rows)
    rep = analysis.write_report(tmp_path / "runs.csv", tmp_path)
    text = (tmp_path / "results.md").read_text()
    assert "| load | 2kg |" in text and "| cable_uncertainty | U(-0.5,0.5) |" in text
    # the synthetic errors have medians 1, 2, 3 m: ratios about 1/2 and 1/3
    r = rep["ratios"]["load"]
    assert 0.3 < r["dissipative/formation"][0] < 0.8 and 0.2 < r["dissipative/payload_leader"][0] < 0.5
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
    assert all(not r["error"] and float(r["tracking_error_carry_median_m"]) > 0 for k, r in rows.items() if k != specs[2].key)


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
    a = {r["key"]: r["tracking_error_carry_median_m"] for r in runner.read_rows(tmp_path / "runs.csv")}
    b = {r["key"]: r["tracking_error_carry_median_m"] for r in runner.read_rows(local)}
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
        assert 0.0 <= float(r["tracking_error_carry_median_m"]) < 3.0
        assert float(r["thrust_saturated_fraction"]) == 0.0          # 1.5 kg on 3 full airframes
        assert 0.0 <= float(r["neighbours_seen_mean"]) <= 2.0
        assert float(r["cpu_s"]) > 0.0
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
    sink.write({"key": "a/b/c/1", "tracking_error_carry_median_m": 0.5, "robots_down": 2})
    sink.close()
    rows = runner.read_rows(p)
    assert [r["key"] for r in rows] == ["a/b/c/0", "a/b/c/1"]
    assert rows[1]["tracking_error_carry_median_m"] == "0.5" and "robots_down" not in rows[1]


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
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(len(p)) * 1e9
        if s.level == "0":      # the base ring (1.9 m = 0.94 L: its cables start 0.11 m slack in the world)
            assert all(m.robot(k).start_m is None for k in range(1, m.robot_count + 1))
            assert np.all(r <= 0.95 * length)
        else:
            assert np.all(r <= 0.85 * length + 1e-3), (s.key, r, length)
            worst.append(d.min())
    assert len(worst) == 2 * grid.repeats and min(worst) >= 0.8 and np.median(worst) >= 0.98, np.round(worst, 2)


def test_report_lists_cells_in_grid_order_whatever_order_they_were_flown():
    rows = [{"factor": "b", "level": "2"}, {"factor": "a", "level": "1"}, {"factor": "x", "level": "?"},
            {"factor": "b", "level": "1"}]
    got = analysis.in_grid_order(rows, [("a", "1"), ("b", "1"), ("b", "2")])
    assert [(r["factor"], r["level"]) for r in got] == [("a", "1"), ("b", "1"), ("b", "2"), ("x", "?")]
    assert analysis.in_grid_order(rows, None) == rows


def _rows(errors: dict, factor="f", sat=0.0, seen=2.0) -> list[dict]:
    """runs.csv-like rows: errors[(method, level)] = list of per-repeat errors."""
    out = []
    for (m, lev), es in errors.items():
        for k, e in enumerate(es):
            out.append({"key": f"{factor}/{lev}/{m}/{k}", "factor": factor, "level": lev, "method": m,
                        "repeat": str(k), "tracking_error_carry_median_m": str(e),
                        "tracking_error_carry_p95_m": str(2 * e), "tracking_error_carry_max_m": str(3 * e),
                        "thrust_saturated_fraction": str(sat), "neighbours_seen_mean": str(seen),
                        "success": str(e < 1.0), "error": ""})
    return out


def test_cell_statistics_and_bite_figures():
    rows = _rows({("dissipative", "a"): [0.2, 0.4, 0.6, 0.8, 5.0]}, sat=0.25, seen=1.5)
    s = analysis.stats(rows)
    assert s["median"] == pytest.approx(0.6) and s["p95"] == pytest.approx(1.2) and s["max"] == pytest.approx(15.0)
    assert s["success"] == 4 and s["success_rate"] == pytest.approx(0.8)
    b = analysis.bite(rows)
    assert b["sat_median"] == pytest.approx(0.25) and b["sat_max"] == pytest.approx(0.25) and b["seen_mean"] == 1.5
    text = analysis.markdown_table(rows)
    assert "0.60 [0.40-0.80] p95 1.20 max 15.00; ok 4/5" in text and "| f | a | 0.250 / 0.250 | 1.50 |" in text


def test_bootstrap_ratio_is_deterministic_paired_and_holds_the_point_estimate():
    rng = np.random.default_rng(3)
    base = rng.lognormal(0.0, 0.3, size=(2, 8))
    errors = {}
    for j, lev in enumerate(("lo", "hi")):
        errors[("dissipative", lev)] = list(0.5 * base[j])       # exactly half, flight by flight
        errors[("dissipative_paper", lev)] = list(0.25 * base[j] * rng.lognormal(0, 0.2, 8))
        errors[("formation", lev)] = list(base[j])
    rows = _rows(errors)
    r1 = analysis.factor_ratios(rows, with_interval=True)["f"]
    r2 = analysis.factor_ratios(list(reversed(rows)), with_interval=True)["f"]
    assert r1 == r2                                                # seeded; row order does not matter
    assert set(r1) == {"dissipative/formation", "dissipative_paper/formation"}
    pt, lo, hi = r1["dissipative/formation"]
    assert pt == pytest.approx(0.5) and lo == pytest.approx(0.5) and hi == pytest.approx(0.5)   # paired: no spread
    pt, lo, hi = r1["dissipative_paper/formation"]
    assert lo < pt < hi and 0.15 < lo and hi < 0.4
    text = analysis.markdown_table(rows)
    assert f"{pt:.3f} [{lo:.3f}-{hi:.3f}]" in text and "dissipative_paper/formation" in text
    # a crashed numerator flight drops that repeat from both sides of the pair
    rows[0]["tracking_error_carry_median_m"] = ""
    units = analysis._paired_units(rows, "dissipative", "formation")
    assert [len(a) for a, _ in units] == [8, 7]                    # levels sorted: "hi", "lo"
