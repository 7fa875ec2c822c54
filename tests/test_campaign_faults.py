"""Combined-fault campaign (issue 13): the draws, the runs.csv fault columns, the first failed
criterion, the per-fault-kind report, and the gnss_glitch event. No flights: cheap."""
from __future__ import annotations

import copy
import types
from pathlib import Path

import numpy as np
import pytest

from mission.loader import parse_mission
from sim.swarm_events import GNSS_FAILURE, MissionEvents
from swarmlift.campaign import analysis
from swarmlift.campaign import faults as F
from swarmlift.campaign import grid as G

ROOT = Path(__file__).resolve().parents[1]
FAULT_TYPES = ("motor_failure", "link_loss", "gnss_glitch", "perception_dropout")
NOMINAL_CABLE_M = 3.5          # faults.yaml: the field geometry (3.5 m cables on a 2.0 m ring)


@pytest.fixture(scope="module")
def grid():
    return G.load_grid(ROOT / "mission/campaigns/faults.yaml")


@pytest.fixture(scope="module")
def specs(grid):
    return G.expand(grid)


def test_preset_is_200_flights_shared_over_the_methods(grid, specs):
    assert grid.kind == "faults" and grid.methods == list(G.METHODS)
    assert len(specs) == len(G.METHODS) * int(np.ceil(200 / len(G.METHODS))) >= 200
    one = G.load_grid(ROOT / "mission/campaigns/faults.yaml", methods=["dissipative"])   # --methods
    assert one.repeats == 200 and len(G.expand(one)) == 200
    two = G.load_grid(ROOT / "mission/campaigns/faults.yaml", methods=["formation", "payload_leader"])
    assert two.repeats == 100 and [s.seed for s in G.expand(two)][::2] == [s.seed for s in G.expand(one)][:100]
    with pytest.raises(G.GridError, match="unknown method 'nope'"):
        G.load_grid(ROOT / "mission/campaigns/faults.yaml", methods=["dissipative", "nope"])


def test_every_flight_draws_every_fault_kind_within_its_ranges(grid, specs):
    spec = grid.factors["fault"][0]["combined_faults"]
    motors = set()
    per_seed = {}
    for s in specs:
        m = G.build_mission(s)
        per_seed.setdefault(s.seed, []).append(s.mission)
        by = {e.type: e for e in m.events}
        assert sorted(e.type for e in m.events) == sorted(FAULT_TYPES)          # each kind exactly once
        assert len({e.robot for e in m.events}) == 4                             # four different robots
        for kind in FAULT_TYPES:
            lo, hi = spec[kind]["t_s"]
            assert lo <= by[kind].t_s <= hi, (s.key, kind, by[kind].t_s)
        for kind in ("link_loss", "gnss_glitch", "perception_dropout"):
            lo, hi = spec[kind]["duration_s"]
            assert lo <= by[kind].duration_s <= hi
        assert by["gnss_glitch"].failure == "wrong"
        motors.add(by["motor_failure"].motor)
        lm = m.robot(1).link_model
        assert all(m.robot(k).link_model == lm for k in range(1, 6))            # every link
        assert 0 <= lm.loss <= 0.1 and 0.02 <= lm.latency_s <= 0.1 and 0 <= lm.jitter_s <= 0.02
        assert len(m.world.wind.gusts) == 2 and m.world.wind.beaufort == 4 and m.world.wind.turbulence == "light"
        for g in m.world.wind.gusts:
            assert 10.0 <= g.t_s <= 35.0 and 2.0 <= g.duration_s <= 4.0
            assert np.hypot(*g.amplitude_m_s[:2]) == pytest.approx(3.0, abs=2e-3)
        truth = m.world_truth()
        assert 0.75 * 5.0 <= truth.payload.mass_kg <= 1.25 * 5.0
        for k in range(1, 6):
            assert NOMINAL_CABLE_M * 0.6 - 1e-3 <= truth.robot(k).cable_length_m <= NOMINAL_CABLE_M * 1.4 + 1e-3
    assert motors == {None, 1, 2, 3, 4}                       # all motors, and each single motor
    assert len(per_seed) == grid.repeats
    for ms in per_seed.values():                              # common random numbers over methods
        strip = [{k: v for k, v in mm.items() if k not in ("name", "controller")} for mm in ms]
        assert all(x == strip[0] for x in strip)


def test_draws_are_truth_only_the_robots_fly_nominal_values(specs):
    m = G.build_mission(specs[0])
    assert m.world_truth().payload.mass_kg != pytest.approx(5.0)
    for k in range(1, 6):
        view = m.robot_view(k)
        assert view.payload.mass_kg == 5.0 and view.robot(k).cable_length_m == NOMINAL_CABLE_M
        assert view.events == []                              # faults are not announced to anybody
        assert m.robot_truth(k).cable_length_m != NOMINAL_CABLE_M


def test_seeds_are_recorded_and_reproduce_the_draws(grid, specs):
    again = G.expand(grid)
    assert [s.seed for s in again] == [s.seed for s in specs]
    assert all(a.mission == b.mission and a.mission["seed"] == a.seed for a, b in zip(again, specs))
    reps = [s for s in specs if s.method == "dissipative"]
    assert len({s.seed for s in reps}) == len(reps)
    assert len({tuple((e["robot"], e["t_s"]) for e in s.mission["events"]) for s in reps}) == len(reps)


def test_fault_columns_from_a_mission():
    base = G.load_grid(ROOT / "mission/campaigns/faults.yaml").base_mission
    m = copy.deepcopy(base)
    m["payload"]["truth"] = {"mass_kg": 6.0}
    m["robots"]["list"] = [{}, {"truth": {"cable_length_m": 0.6 * NOMINAL_CABLE_M}}, {}, {},
                           {"truth": {"cable_length_m": 1.25 * NOMINAL_CABLE_M}}]
    m["robots"]["defaults"]["link_model"] = {"loss": 0.05, "latency_s": 0.08, "jitter_s": 0.01}
    m["events"] = [{"type": "link_loss", "robot": 2, "t_s": 12.0, "duration_s": 4.0},
                   {"type": "motor_failure", "robot": 3, "t_s": 20.0, "motor": 2},
                   {"type": "gnss_glitch", "robot": 4, "t_s": 14.0, "duration_s": 1.5}]
    c = F.fault_columns(parse_mission(m))
    assert c["motor_failure_robot"] == 3 and c["motor_failure_motor"] == 2 and c["motor_failure_t_s"] == 20.0
    assert (c["link_loss_robot"], c["link_loss_t_s"], c["link_loss_duration_s"]) == (2, 12.0, 4.0)
    assert (c["gnss_glitch_robot"], c["gnss_glitch_duration_s"]) == (4, 1.5) and "perception_dropout_robot" not in c
    assert (c["link_loss_rate"], c["link_latency_s"], c["link_jitter_s"]) == (0.05, 0.08, 0.01)
    assert c["payload_mass_scale"] == 1.2 and c["cable_scale_min"] == pytest.approx(0.6) and c["cable_scale_max"] == 1.25
    assert (c["wind_beaufort"], c["gusts"], c["gnss_noise_m"]) == (4, 0, 0.05)
    assert c["faults"] == "motor_failure;link_loss;gnss_glitch;link_model;payload_mass;cable_length;wind"
    assert set(c) <= set(F.COLUMNS)


def _summary(**kw) -> dict:
    s = {"success": False, "failed_criteria": [], "released": True, "interrupted": False,
         "failure_times_s": {"contact": None, "robot_down": None, "dropped": None}}
    s.update(kw)
    return s


def test_first_failure_from_synthetic_summaries():
    assert F.first_failure(_summary(success=True)) == ""
    assert F.first_failure(_summary(error="boom", failed_criteria=["error: boom"])) == "error"
    both = ["2 collisions", "robots down while the payload hung: [3]"]
    assert F.first_failure(_summary(failed_criteria=both, failure_times_s={
        "contact": 21.4, "robot_down": 18.0, "dropped": None})) == "robot_down"
    assert F.first_failure(_summary(failed_criteria=both + ["payload dropped"], failure_times_s={
        "contact": 5.1, "robot_down": 18.0, "dropped": 30.0})) == "contact"
    # a tie goes to the criterion named first (contact, robot_down, dropped)
    assert F.first_failure(_summary(failed_criteria=["payload dropped"] + both, failure_times_s={
        "contact": 9.0, "robot_down": 9.0, "dropped": 9.0})) == "contact"
    # a time for a criterion that did not fail (allowed by the mission) is ignored
    assert F.first_failure(_summary(failed_criteria=["payload dropped"], failure_times_s={
        "contact": 3.0, "robot_down": None, "dropped": 25.0})) == "dropped"
    nd = "not delivered (error 3.1 m, tolerance 1.5 m, released {})"
    assert F.first_failure(_summary(failed_criteria=[nd.format(False)], released=False)) == "released"
    assert F.first_failure(_summary(failed_criteria=[nd.format(True)], released=True)) == "delivered"
    assert F.first_failure(_summary(failed_criteria=["tension balance 3.2 > 2.0"])) == "other"


def _row(i: int, ok: bool, motor: str, first: str) -> dict:
    return {"key": f"fault/combined/dissipative/{i}", "method": "dissipative", "factor": "fault", "level": "combined",
            "repeat": str(i), "seed": str(100 + i), "success": str(ok), "first_failure": "" if ok else first,
            "failed_criteria": "" if ok else "1 collisions", "motor_failure_robot": "2", "motor_failure_motor": motor,
            "motor_failure_t_s": "20.0", "link_loss_duration_s": "2.0" if i % 2 else "4.0",
            "faults": "motor_failure;link_loss", "cpu_s": "10.0", "sim_s": "40.0"}


def test_fault_report_per_kind_first_failures_worst_flights_and_wilson_numbers():
    rows = [_row(i, ok=i < 6, motor="all" if i < 8 else "3", first="contact" if i < 9 else "dropped")
            for i in range(10)]                         # 6 of 10 succeed; 8 all-motor flights, 6 of them ok
    text, res = analysis.fault_report(rows)
    lo, hi = analysis.wilson_interval(6, 10)
    assert res["dissipative"]["successes"] == 6 and res["dissipative"]["ci95"] == [lo, hi]
    assert f"| dissipative | **all cases** | 10 | 6 | 60.0 % | {100 * lo:.1f}-{100 * hi:.1f} % |" in text
    assert lo == pytest.approx(0.3127, abs=1e-3) and hi == pytest.approx(0.8318, abs=1e-3)
    lo8, hi8 = analysis.wilson_interval(6, 8)
    assert f"| motor failure | all motors | 6/8 75 % [{100 * lo8:.0f}-{100 * hi8:.0f}] |" in text
    assert "| motor failure | one motor | 0/2 0 % [0-66] |" in text       # Wilson (0, 2): [0, 0.658]
    assert "| link loss | 1-3 s | 3/5 60 % [23-88] |" in text            # odd repeats; 1, 3, 5 succeed
    assert res["dissipative"]["first_failure"] == {"contact": 3, "robot_down": 0, "dropped": 1, "released": 0,
                                                   "delivered": 0, "other": 0, "error": 0}
    worst = text.split("## Worst flights")[1]
    assert "(4 listed, 4 failed)" in worst and worst.index("/9`") < worst.index("/6`")     # dropped ranks first
    assert "motor 3 of robot 2 at 20.0 s" in worst
    assert "Cost: 10 flights, 100 CPU s in the flights, 10.0 s per flight (max 10.0), 0.250 CPU s" in text


def test_bad_combined_faults_get_one_line_errors(grid):
    base = grid.base_mission
    for bad, msg in (({"motor_failure": {"t_s": [30, 10]}}, r"motor_failure.t_s: must be \[low, high\]"),
                     ({"nope": {}}, "must map some of"),
                     ({"link_loss": {"t_s": [1, 2]}}, r"link_loss: needs \['t_s', 'duration_s'\]"),
                     ({"gusts": {"t_s": [1, 2], "duration_s": [1, 2], "count": 2.5}}, "gusts.count"),
                     ({"gnss_glitch": {"t_s": [1, 2], "duration_s": [1, 2], "failure": "jam"}}, "failure: must be")):
        with pytest.raises(G.GridError, match=msg):
            G.parse_grid({"name": "x", "kind": "faults", "base_mission": base,
                          "factors": {"f": [{"label": "a", "combined_faults": bad}]}})
    small = dict(copy.deepcopy(base), robots={"count": 3, "ring_radius_m": 1.2})
    four = {k: {"t_s": [10, 11], "duration_s": [1, 2]} for k in ("link_loss", "gnss_glitch", "perception_dropout")}
    with pytest.raises(G.GridError, match="4 robot faults need as many robots, the mission has 3"):
        G.parse_grid({"name": "x", "base_mission": small, "factors": {"f": [{"label": "a", "combined_faults": dict(
            four, motor_failure={"t_s": [10, 11]})}]}})


class _Est:
    def __init__(self, n):
        self.gnss_fault = np.zeros(n, dtype=np.int64)

    def set_gnss_fault(self, i, failure_type):
        self.gnss_fault[i] = failure_type


def test_gnss_glitch_event_sets_and_clears_the_estimators_gnss_fault():
    from mission.schema import GnssGlitchEvent
    world = types.SimpleNamespace(t_s=0.0, autopilot=types.SimpleNamespace(est=_Est(3)))
    ev = MissionEvents([GnssGlitchEvent(type="gnss_glitch", robot=2, t_s=1.0, duration_s=2.5)], world, [None] * 3)
    ev.update(0.98)
    assert not world.autopilot.est.gnss_fault.any()
    ev.update(1.0)
    assert list(world.autopilot.est.gnss_fault) == [0, GNSS_FAILURE["wrong"], 0] and GNSS_FAILURE["wrong"] == 4
    ev.update(3.48)
    assert world.autopilot.est.gnss_fault[1] == 4
    ev.update(3.5)
    assert not world.autopilot.est.gnss_fault.any()
    assert [(e.t_s, e.type, e.robot) for e in ev.log] == [(1.0, "gnss_glitch", 2), (3.5, "gnss_restored", 2)]
    px4 = types.SimpleNamespace(t_s=0.0, autopilot=None)     # PX4 is the autopilot: nothing to set here
    ev = MissionEvents([GnssGlitchEvent(type="gnss_glitch", robot=1, t_s=0.0, duration_s=1.0, failure="stuck")],
                       px4, [None])
    ev.update(0.0)
    assert [e.type for e in ev.log] == ["gnss_glitch_skipped"]


def test_a_kinds_draw_does_not_depend_on_the_other_kinds(grid):
    """A twin level without the four event faults flies the same truth, links and gusts
    (how the slice's 'conditions only' twin is built, docs/CAMPAIGN.md)."""
    level = grid.factors["fault"][0]
    twin = copy.deepcopy(level)
    for k in FAULT_TYPES:
        twin["combined_faults"].pop(k)
    for seed in (1, 2, 3):
        a, b = G.apply_level(grid.base_mission, level, seed), G.apply_level(grid.base_mission, twin, seed)
        assert b["events"] == [] and len(a["events"]) == 4
        assert a["world"] == b["world"] and a["robots"] == b["robots"] and a["payload"] == b["payload"]


def test_methods_option_keeps_the_grid_files_entry_for_a_listed_name():
    """`--methods dissipative` on fig5_quick flies the file's tuned dissipative entry (its gains),
    not a bare `dissipative`; an unlisted name is the bare method."""
    full = G.load_grid(ROOT / "mission/campaigns/fig5_quick.yaml")
    one = G.load_grid(ROOT / "mission/campaigns/fig5_quick.yaml", methods=["dissipative"])
    assert one.methods == ["dissipative"]
    assert one.controller_of("dissipative") == full.controller_of("dissipative")
    assert one.controller_of("dissipative")["gains"]["k_track"] == pytest.approx(29.8549)
    bare = G.load_grid(ROOT / "mission/campaigns/faults.yaml", methods=["dissipative"])
    assert not bare.controller_of("dissipative").get("gains")
