"""Flight report writers on a synthetic flight with known numbers (no simulator needed)."""
from __future__ import annotations

import csv
import json
import types

import numpy as np
import pytest

from mission import MISSION_DIR
from mission.loader import load_mission
from swarmlift.report.csv_writer import COLUMNS, write_timeseries_csv
from swarmlift.report.plots import write_plots
from swarmlift.report.recorder import FlightRecorder, RobotTelemetry, min_separation, tilt_deg
from swarmlift.report.rrd import RrdLogger, entity_paths, read_scalars
from swarmlift.report.summary import delivery_target_m, summarize

N = 3
TENSION = np.array([4.0, 5.0, 6.0])   # N, constant while hanging


def synthetic_flight(mission, rate_hz=20.0, t_end=30.0, release_at=28.0, lag_m=0.1, down_robot=None,
                     rest_lag_m=None):
    """Payload: lift 0->3 m (0-5 s), carry to x=5 (5-15 s), lower to the ground (15-25 s).
    Reference lag `lag_m` (before transport_start_s = 9 s: `rest_lag_m` if given). Robot 1's
    thrust is saturated for 10.025 <= t < 12.075 s (41 samples), robot 2's for 5-8 s (before the
    transport window); robots 1, 2 see 2 neighbours, robot 3 none before 9 s and 1 after."""
    rec = FlightRecorder(N, rate_hz)
    dt = 0.002
    samples = []
    target = delivery_target_m(mission)
    for step in range(int(t_end / dt) + 1):
        t = step * dt
        if not rec.due(t):
            continue
        if t < 5:
            p = [0, 0, 0.075 + 3 * t / 5]
        elif t < 15:
            p = [5 * (t - 5) / 10, 0, 3.075]
        elif t < 25:
            p = [5, 0, 3.075 - 3 * (t - 15) / 10]
        else:
            p = list(target)
        p = np.array(p, float)
        attached = np.full(N, t < release_at)
        hanging = t < 25.0
        ang = 2 * np.pi * np.arange(N) / N
        robots = p + np.stack([1.2 * np.cos(ang), 1.2 * np.sin(ang), np.full(N, 1.6)], axis=1)
        if down_robot is not None and 8.0 <= t < 10.0:   # on the ground mid-carry, still hooked
            robots[down_robot, 2] = 0.2
        st = types.SimpleNamespace(
            t_s=t, robot_pos_m=robots, robot_vel_m_s=np.zeros((N, 3)) + [0.5, 0, 0],
            robot_quat_xyzw=np.tile([0.0, np.sin(np.radians(5) / 2), 0.0, np.cos(np.radians(5) / 2)], (N, 1)),
            payload_pos_m=p, payload_vel_m_s=np.zeros(3), attached=attached,
            tension_n=np.where(attached & hanging, TENSION, 0.0), wind_m_s=np.tile([2.0, 0, 0], (N, 1)),
            thrust_saturated=np.array([10.025 <= t < 12.075, 5.0 <= t < 8.0, False]))
        lag = lag_m if rest_lag_m is None or t >= 9.0 else rest_lag_m
        ref = np.tile(p + [lag, 0, 0], (N, 1))
        tel = RobotTelemetry(ref_m=robots + 0.01, node_m=robots + [0, 0, 1.0], payload_ref_m=ref,
                             mode=["carry"] * N, neighbours_seen=np.array([2, 2, 0 if t < 9.0 else 1]))
        samples.append(rec.record(st, tel))
    return rec, samples


@pytest.fixture(scope="module")
def mission():
    return load_mission(MISSION_DIR / "carry_short.yaml")


def test_helpers():
    assert min_separation(np.array([[0, 0, 0], [3, 4, 0], [10, 0, 0.0]])) == pytest.approx(5.0)
    pts = np.random.default_rng(0).uniform(0, 100, (200, 3))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(200) * 1e9
    assert min_separation(pts) == pytest.approx(d.min())
    q = np.array([[0, np.sin(np.radians(30) / 2), 0, np.cos(np.radians(30) / 2)], [0, 0, 0, 1.0]])
    assert tilt_deg(q) == pytest.approx([30.0, 0.0], abs=1e-6)


def test_recorder_samples_on_its_grid_and_tells_the_last_time(mission):
    rec = FlightRecorder(N, 20.0)
    assert rec.last_t_s is None and len(rec) == 0
    rec2, samples = synthetic_flight(mission, t_end=1.0)
    t = [s["t_s"] for s in samples]
    assert rec2.last_t_s == t[-1] == pytest.approx(1.0) and len(rec2) == len(t) == 21
    assert np.diff(t) == pytest.approx(0.05)


def test_a_sample_taken_in_two_halves_is_the_sample():
    """record_truth then record_status (the runner's late sample: the truth half while the stacks
    step) store and return what record does, key by key and bit by bit, and advance the clock and
    the max tilt the same (NaN quaternion rows included)."""
    rng = np.random.default_rng(5)
    n = 4
    q = rng.normal(size=(n, 4))
    q[2] = np.nan
    st = types.SimpleNamespace(t_s=1.25, robot_pos_m=rng.normal(size=(n, 3)), robot_vel_m_s=rng.normal(size=(n, 3)),
                               robot_quat_xyzw=q / np.linalg.norm(q, axis=1, keepdims=True),
                               tension_n=rng.random(n), attached=np.array([True, False, True, True]),
                               payload_pos_m=rng.normal(size=3), payload_vel_m_s=rng.normal(size=3),
                               wind_m_s=rng.normal(size=(n, 3)), thrust_saturated=np.array([False, True, False, False]))
    ref = rng.normal(size=(n, 3))
    ref[1] = np.nan
    tel = RobotTelemetry(ref, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), ["INIT", "LIFT", "LIFT", "DONE"],
                         np.array([1, 0, 3, 2]))
    a, b = FlightRecorder(n, 10.0), FlightRecorder(n, 10.0)
    sa = a.record(st, tel)
    sb = b.record_status(b.record_truth(st), tel)
    assert list(sa) == list(sb) and len(sa) == 16
    for k in sa:
        u, v = sa[k], sb[k]
        assert (np.asarray(u).tobytes() == np.asarray(v).tobytes() if k != "mode" else u == v), k
    assert a._next_t == b._next_t == pytest.approx(1.3) and a.max_tilt_deg == b.max_tilt_deg
    st.t_s, st.robot_quat_xyzw = 1.3, np.nan_to_num(st.robot_quat_xyzw, nan=0.5)
    a.record(st, tel)
    b.record_status(b.record_truth(st), tel)
    assert a._next_t == b._next_t == pytest.approx(1.4) and a.max_tilt_deg == b.max_tilt_deg > 1.0
    assert len(a) == len(b) == 2 and a.data().robot_tilt_deg.tobytes() == b.data().robot_tilt_deg.tobytes()


def test_summary_numbers(mission):
    rec, _ = synthetic_flight(mission)
    d = rec.data()
    assert len(d.t_s) == 601 and np.allclose(np.diff(d.t_s), 0.05)
    s = summarize(mission, d, seed=8, sim_time_s=30.0, wall_time_s=10.0, collisions=0,
                  max_tilt_deg=rec.max_tilt_deg, events=[])
    assert s["tracking_error_m"]["median"] == pytest.approx(0.1, abs=1e-9)
    for k, r in enumerate(s["robots"]):
        assert r["tension_n"]["mean"] == pytest.approx(TENSION[k], rel=0.02)
        assert r["taut_fraction"] > 0.95
    assert s["tension_balance"] == pytest.approx(6.0 / 4.0, rel=0.02)
    assert s["delivered"] and s["released"] and s["delivery_error_m"] < 1e-9
    assert s["success"] and s["failed_criteria"] == [] and s["robots_down"] == []
    assert s["max_tilt_deg"] == pytest.approx(5.0, abs=1e-6)
    assert s["min_separation_m"] == pytest.approx(1.2 * np.sqrt(3), rel=1e-6)
    assert s["realtime_factor"] == pytest.approx(3.0)
    json.dumps(s)


def test_transport_window_figures(mission):
    """Error, saturation and neighbours over the transport window (t >= transport_start_s = 9 s:
    421 of the 601 samples), not the rest before it."""
    rec, _ = synthetic_flight(mission, rest_lag_m=0.5)
    d = rec.data()
    s = summarize(mission, d, seed=8, sim_time_s=30.0, wall_time_s=10.0, collisions=0,
                  max_tilt_deg=rec.max_tilt_deg, events=[])
    assert s["tracking_error_m"]["max"] == pytest.approx(0.5, abs=1e-9)         # whole flight: the rest too
    assert s["tracking_error_carry_m"]["max"] == pytest.approx(0.1, abs=1e-9)
    assert s["tracking_error_carry_m"]["median"] == pytest.approx(0.1, abs=1e-9)
    sat = [r["thrust_saturated_fraction"] for r in s["robots"]]
    assert sat == pytest.approx([41 / 421, 0.0, 0.0], abs=1e-12)                 # robot 2's was before 9 s
    assert s["thrust_saturated_fraction"] == pytest.approx(41 / 421, abs=1e-12)
    assert s["neighbours_seen_mean"] == pytest.approx(5.0 / 3.0, abs=1e-12)
    json.dumps(s)


def test_failed_criteria(mission):
    rec, _ = synthetic_flight(mission, release_at=100.0)       # never released
    s = summarize(mission, rec.data(), seed=8, sim_time_s=30.0, wall_time_s=1.0, collisions=2,
                  max_tilt_deg=0.0, events=[], interrupted=True)
    assert not s["success"] and not s["delivered"] and not s["released"]
    text = " ".join(s["failed_criteria"])
    assert "interrupted" in text and "not delivered" in text and "2 collisions" in text


def test_robot_down_during_the_carry_fails_the_flight(mission):
    rec, _ = synthetic_flight(mission, down_robot=1)
    s = summarize(mission, rec.data(), seed=8, sim_time_s=30.0, wall_time_s=1.0, collisions=0,
                  max_tilt_deg=0.0, events=[])
    assert s["robots_down"] == [2] and s["delivered"] and not s["success"]
    assert any("robots down" in f for f in s["failed_criteria"])
    ok = mission.model_copy(update={"success": mission.success.model_copy(update={"allow_robot_down": True})})
    s2 = summarize(ok, rec.data(), seed=8, sim_time_s=30.0, wall_time_s=1.0, collisions=0,
                   max_tilt_deg=0.0, events=[])
    assert s2["robots_down"] == [2] and s2["success"]


def test_max_tilt_criterion_fails_a_flipped_robot_that_is_not_down(mission):
    """A robot flipped in the air (hanging on its cable, far from the ground) is not in
    robots_down; success.max_tilt_deg catches it: 120 deg fails a 60 deg limit, 5 deg passes."""
    rec, _ = synthetic_flight(mission)
    strict = mission.model_copy(update={"success": mission.success.model_copy(update={"max_tilt_deg": 60.0})})
    s = summarize(strict, rec.data(), seed=8, sim_time_s=30.0, wall_time_s=1.0, collisions=0,
                  max_tilt_deg=120.0, events=[])
    assert s["robots_down"] == [] and s["delivered"] and not s["success"]
    assert s["failed_criteria"] == ["max tilt 120.0 deg > 60.0 deg"]
    s = summarize(strict, rec.data(), seed=8, sim_time_s=30.0, wall_time_s=1.0, collisions=0,
                  max_tilt_deg=rec.max_tilt_deg, events=[])
    assert s["max_tilt_deg"] == pytest.approx(5.0, abs=1e-6) and s["success"]


def test_a_motor_failed_robot_is_the_fault_not_a_failed_flight(mission):
    """Robot 2 loses all motors at 7 s and falls: its ground contact and its being down are the
    injected fault; a robot-robot contact between healthy robots still fails the flight."""
    rec, _ = synthetic_flight(mission, down_robot=1)
    fault = [{"t_s": 7.0, "type": "motor_failure", "robot": 2, "motor": "all"}]
    hits = [(8.0, 1, -1, "robot-ground"), (8.1, 0, 1, "robot-robot")]
    s = summarize(mission, rec.data(), seed=8, sim_time_s=30.0, wall_time_s=1.0, collisions=2,
                  max_tilt_deg=0.0, events=fault, collision_events=hits)
    assert s["robots_down"] == [] and s["motor_failed_robots"] == [2]
    assert s["collisions"] == 2 and s["collisions_healthy"] == 0 and s["success"]
    s = summarize(mission, rec.data(), seed=8, sim_time_s=30.0, wall_time_s=1.0, collisions=3,
                  max_tilt_deg=0.0, events=fault, collision_events=hits + [(9.0, 0, 2, "robot-robot")])
    assert s["collisions_healthy"] == 1 and not s["success"] and "1 collisions" in s["failed_criteria"]
    one = [{"t_s": 7.0, "type": "motor_failure", "robot": 2, "motor": 3}]   # one of four: it falls too
    s = summarize(mission, rec.data(), seed=8, sim_time_s=30.0, wall_time_s=1.0, collisions=2,
                  max_tilt_deg=0.0, events=one, collision_events=hits)
    assert s["motor_failed_robots"] == [2] and s["collisions_healthy"] == 0 and s["success"]
    s = summarize(mission, rec.data(), seed=8, sim_time_s=30.0, wall_time_s=1.0, collisions=2,
                  max_tilt_deg=0.0, events=one, collision_events=[(6.9, 0, 1, "robot-robot"), (8.0, 1, -1, "x")])
    assert s["collisions_healthy"] == 1 and not s["success"]      # before its failure it was healthy
    late = [{"t_s": 20.0, "type": "motor_failure", "robot": 2, "motor": "all"}]   # down before it failed
    s = summarize(mission, rec.data(), seed=8, sim_time_s=30.0, wall_time_s=1.0, collisions=0,
                  max_tilt_deg=0.0, events=late, collision_events=[])
    assert s["robots_down"] == [2] and not s["success"]


def test_csv_rrd_and_plots_agree_with_summary(mission, tmp_path):
    rec, samples = synthetic_flight(mission)
    path = tmp_path / "telemetry.rrd"
    log = RrdLogger(mission, path)
    for s in samples:
        log.log_sample(s)
    d = rec.data()
    log.close(d)
    summary = summarize(mission, d, seed=8, sim_time_s=30.0, wall_time_s=10.0, collisions=0,
                        max_tilt_deg=rec.max_tilt_deg, events=[])

    rows = write_timeseries_csv(tmp_path / "timeseries.csv", d)
    with open(tmp_path / "timeseries.csv", newline="") as fh:
        r = list(csv.DictReader(fh))
    assert list(r[0].keys()) == COLUMNS and len(r) == rows == 601 * (N + 1)
    ts = sorted({float(x["t_s"]) for x in r})
    assert 1.0 / np.median(np.diff(ts)) >= 10.0
    for k in range(1, N + 1):
        tk = np.array([float(x["tension_n"]) for x in r if x["entity"] == f"robot{k}" and float(x["tension_n"]) > 0])
        assert tk.mean() == pytest.approx(summary["tension_n"][str(k)]["mean"], rel=1e-3)
    pay = [x for x in r if x["entity"] == "payload"]
    assert float(pay[-1]["x_m"]) == pytest.approx(summary["final_payload_m"][0], abs=1e-3)

    t, ten = read_scalars(path, "plots/tension")
    assert ten.shape == (601, N) and t[-1] == pytest.approx(30.0)
    hanging = ten[:, 0] > 0
    assert ten[hanging].mean(axis=0) == pytest.approx([summary["tension_n"][str(k)]["mean"] for k in range(1, N + 1)],
                                                      rel=1e-3)
    _, err = read_scalars(path, "plots/tracking_error")
    assert np.median(err) == pytest.approx(summary["tracking_error_m"]["median"], abs=1e-4)
    paths = entity_paths(path)
    assert {"/scene/robots", "/scene/cables", "/scene/payload", "/scene/nodes", "/scene/wind",
            "/scene/trajectories/payload", "/plots/speed"} <= paths
    assert not any("robot1" in p for p in paths)       # robots are batched, not per-entity

    files = write_plots(tmp_path, d, "carry_short")
    assert {f.name for f in files} == {"trajectories_top.png", "trajectories_side.png", "tension.png",
                                       "tension_violin.png", "speed.png"}
    assert all(f.stat().st_size > 10_000 for f in files)


def test_interrupted_recording_is_readable(mission, tmp_path):
    """A logger closed early (as after Ctrl-C) leaves a file rerun can read."""
    _, samples = synthetic_flight(mission, t_end=3.0)
    path = tmp_path / "telemetry.rrd"
    log = RrdLogger(mission, path)
    for s in samples[:20]:
        log.log_sample(s)
    log.close(None)
    t, ten = read_scalars(path, "plots/tension")
    assert len(t) == 20 and t[-1] == pytest.approx(0.95)


def test_inspect_prints_the_viewer_command_without_display(tmp_path, monkeypatch, capsys):
    import argparse

    from swarmlift.report import inspect as insp
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert insp.run(argparse.Namespace(run_dir=str(tmp_path), print_only=False)) == 2
    (tmp_path / "telemetry.rrd").write_bytes(b"")
    assert insp.run(argparse.Namespace(run_dir=str(tmp_path), print_only=False)) == 0
    out = capsys.readouterr().out
    assert "no display" in out and str((tmp_path / "telemetry.rrd").resolve()) in out and "rerun" in out


def test_rrd_of_a_large_swarm_is_batched_and_small(tmp_path):
    """300 robots: the same 8 entities as 3 robots (no per-robot path), the tension plot reduced to
    [min, mean, max] of the hooked robots, and under 80 bytes per robot per sample on disk."""
    from mission.loader import parse_mission
    from swarmlift.report.rrd import TENSION_SERIES_MAX
    n, samples = 300, 40
    base = load_mission(MISSION_DIR / "swarm_500.yaml")
    data = base.model_dump(mode="json", by_alias=True, exclude_unset=True)
    data["robots"]["count"] = n
    m = parse_mission(data)
    path = tmp_path / "telemetry.rrd"
    log = RrdLogger(m, path)
    rng = np.random.default_rng(1)
    attached = np.arange(n) != 7                      # robot 8 released: not in the reduction
    for k in range(samples):
        pos = rng.uniform(-20.0, 20.0, (n, 3))
        ten = np.linspace(5.0, 15.0, n) + k
        ten[7] = 1000.0
        log.log_sample({"t_s": 0.1 * k, "robot_pos_m": pos, "attached": attached, "tension_n": ten,
                        "payload_pos_m": np.array([0.0, 0.0, 1.0]), "node_m": pos - [0.0, 0.0, 1.0],
                        "wind_m_s": np.array([2.0, 0.0, 0.0]), "payload_vel_m_s": np.zeros(3),
                        "robot_vel_m_s": np.zeros((n, 3)), "payload_ref_m": np.array([0.0, 0.0, 1.1])})
    log.close(None)
    assert n > TENSION_SERIES_MAX
    paths = {p for p in entity_paths(path) if p.startswith(("/scene", "/plots"))}
    assert paths == {"/scene", "/scene/robots", "/scene/nodes", "/scene/payload", "/scene/cables", "/scene/wind",
                     "/plots/tension", "/plots/speed", "/plots/tracking_error"}
    t, ten = read_scalars(path, "plots/tension")
    assert ten.shape == (samples, 3) and t[-1] == pytest.approx(3.9)
    hooked = np.delete(np.linspace(5.0, 15.0, n), 7)
    assert ten[-1] == pytest.approx([hooked.min() + 39, hooked.mean() + 39, hooked.max() + 39])
    assert path.stat().st_size < 80 * n * samples
