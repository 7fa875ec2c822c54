"""Mission files: every shipped mission validates; bad input gives one clear line per problem."""
from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from mission import DEFAULT_MISSION, MISSION_DIR
from mission.loader import MissionError, load_mission, parse_mission

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted(MISSION_DIR.glob("*.yaml"))
BASE = yaml.safe_load((MISSION_DIR / "carry_short.yaml").read_text())


def test_the_required_missions_are_shipped():
    names = {p.stem for p in SHIPPED}
    assert {"five_robots_terrace", "uncertain_cables", "heterogeneous_capacity", "unplug_and_play",
            "limited_vision", "swarm_500", "hover_short", "carry_short"} <= names
    assert DEFAULT_MISSION.name == "five_robots_terrace.yaml"


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_mission_validates_and_says_its_frame(path):
    m = load_mission(path)
    assert m.name == path.stem
    assert "frame: ENU" in path.read_text()     # explicit in every file
    starts = m.robot_start_positions()
    assert starts.shape == (m.robot_count, 3)
    d = np.linalg.norm(starts[:, None, :2] - starts[None, :, :2], axis=-1) + np.eye(m.robot_count) * 1e9
    assert d.min() > 1.0, "robots start closer than 1 m"


def test_paper_missions_match_the_paper():
    m = load_mission(MISSION_DIR / "five_robots_terrace.yaml")
    assert (m.robot_count, m.payload.mass_kg, m.world.wind.beaufort) == (5, 5.0, 4)
    lift = [g for g in m.goals if g.type == "lift"][0]
    goto = [g for g in m.goals if g.type == "goto"][0]
    lower = [g for g in m.goals if g.type == "lower"][0]
    assert lift.altitude_m == 15.0 and abs(np.hypot(*goto.position_m[:2]) - 34.0) < 1.0
    assert m.platform(lower.platform).top_z_m == 5.0
    assert [g.type for g in m.goals][-3:-1] == ["lower", "release"]
    m = load_mission(MISSION_DIR / "uncertain_cables.yaml")
    assert [m.robot(k).cable_length_m for k in range(1, 5)] == [3.0, 3.5, 4.0, 4.5] and m.payload.mass_kg == 4
    m = load_mission(MISSION_DIR / "heterogeneous_capacity.yaml")
    assert [m.robot(k).counterweight_kg for k in range(1, 5)] == [0.0, 0.5, 0.5, 0.0]
    assert m.robot(2).cable_length_m == 2.5     # defaults merged into list entries
    m = load_mission(MISSION_DIR / "unplug_and_play.yaml")
    assert [(e.type, e.t_s, e.robot) for e in m.events] == [("release", 40.0, 2)] and m.payload.mass_kg == 4
    m = load_mission(MISSION_DIR / "limited_vision.yaml")
    starts = m.robot_start_positions()
    d = np.linalg.norm(starts[:, None] - starts[None], axis=-1)
    seen = (d < m.robot(1).perception_range_m).sum(axis=1) - 1
    assert m.robot_count == 10 and seen.max() < 9 and seen.min() >= 1   # part of the swarm hidden
    m = load_mission(MISSION_DIR / "swarm_500.yaml")
    assert m.robot_count == 500 and m.sensors.mode == "geometric"


def _err(data) -> list[str]:
    with pytest.raises(MissionError) as ei:
        parse_mission(data)
    return str(ei.value).splitlines()


def _with(**changes):
    d = copy.deepcopy(BASE)
    for path, value in changes.items():
        node = d
        keys = path.split("__")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node.setdefault(k, {})
        node[keys[-1]] = value
    return d


@pytest.mark.parametrize("changes, expected", [
    ({"payload__mass_kg": -1}, "payload.mass_kg: must be > 0, got -1"),
    ({"payload__mass_kg": "heavy"}, "payload.mass_kg: must be a valid number"),
    ({"payload__colour": "red"}, "payload.colour: unknown key"),
    ({"robots": {"list": [{"cable_length_m": 2}, {"cable_length_m": 2}, {"cable_length_m": -1}]}},
     "robots.list[2].cable_length_m: must be > 0, got -1"),
    ({"robots__count": 0}, "robots.count: must be >= 1, got 0"),
    ({"goals": [{"type": "fly"}]}, "goals[0].type: unknown type 'fly'"),
    ({"goals": [{"altitude_m": 3}]}, "goals[0].type: missing"),
    ({"goals": [{"type": "lift"}]}, "goals[0].altitude_m: Field required"),
    ({"events": [{"type": "explode", "t_s": 1, "robot": 1}]}, "events[0].type: unknown type 'explode'"),
    ({"events": [{"type": "release", "t_s": 1, "robot": 9}]}, "events[0].robot: there are 3 robots, got 9"),
    ({"events": [{"type": "link_loss", "t_s": 1, "robot": 1, "duration_s": -2}]},
     "events[0].duration_s: must be > 0, got -2"),
    ({"events": [{"type": "release", "t_s": 1000, "robot": 1}]}, "events[0].t_s: must be < duration_s"),
    ({"goals": [{"type": "lower", "platform": "roof"}]}, "goals[0].platform: no platform named 'roof'"),
    ({"frame": "NED"}, "frame: must be 'ENU', got 'NED'"),
    ({"world__wind": {"beaufort": 4, "speed_m_s": 3}}, "world.wind: give either beaufort or speed_m_s"),
    ({"world__wind": {"beaufort": 13}}, "world.wind.beaufort: must be <= 12, got 13"),
    ({"robots__defaults__start_m": [1, 2]}, "robots.defaults.start_m"),
    ({"success__delivery_tolerance_m": 0}, "success.delivery_tolerance_m: must be > 0, got 0"),
    ({"controller__takeoff": {"pretension_fraction": 0.3}}, "controller.takeoff: pretension_fraction needs hold_position"),
    ({"controller__takeoff": {"hold_position": "yes"}}, "controller.takeoff.hold_position: "),
    ({"controller__takeoff": {"hold_position": True, "pretension_cable_range": [1.2, 1.4]}},
     "controller.takeoff: pretension_cable_range: need 0 < shortest <= 1 <= longest"),
    ({"controller__takeoff": {"climb": 1}}, "controller.takeoff.climb: unknown key"),
    ({"controller__takeoff": {"warm_handover": True}}, "controller.takeoff: warm_handover needs hold_position"),
    ({"controller__takeoff": {"hold_position": True, "warm_hold_share": 1.0}},
     "controller.takeoff: warm_hold_share needs warm_handover"),
    ({"controller__takeoff": {"hold_position": True, "handover_tension_fraction": 0.8}},
     "controller.takeoff: handover_tension_fraction needs pretension_fraction"),
    ({"controller__takeoff": {"hold_position": True, "pretension_fraction": 0.3, "handover_tension_fraction": 0.8,
                              "handover_rise_m": 2.5}},
     "controller.takeoff: handover_tension_fraction needs handover_rise_m < 2.0"),
])
def test_bad_field_is_named(changes, expected):
    lines = _err(_with(**changes))
    assert any(line.startswith(expected) for line in lines), lines


def test_several_problems_give_several_lines():
    d = _with(payload__mass_kg=-1, controller__max_speed_m_s=-3, bogus=1)
    lines = _err(d)
    assert len(lines) == 3
    assert {l.split(":")[0] for l in lines} == {"payload.mass_kg", "controller.max_speed_m_s", "bogus"}


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(MissionError, match="no such mission file"):
        load_mission(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\npayload: {mass_kg: 1\n")
    with pytest.raises(MissionError, match=r"not valid YAML \(line \d+, column \d+\)"):
        load_mission(bad)
    bad.write_text("- just\n- a list\n")
    with pytest.raises(MissionError, match="must be a YAML mapping"):
        load_mission(bad)


def test_join_requires_a_detached_robot():
    lines = _err(_with(events=[{"type": "join", "t_s": 5, "robot": 2}]))
    assert lines[0].startswith("events[0]: robot 2 joins but starts attached")
    d = _with(events=[{"type": "join", "t_s": 5, "robot": 2}],
              robots={"count": 3, "list": [{}, {"attached": False}, {}]})
    assert parse_mission(d).robot(2).attached is False


def test_validate_command_exit_codes(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_with(payload__mass_kg=-1)))
    run = lambda *a: subprocess.run([sys.executable, "-m", "swarmlift.cli", "validate", *a], cwd=ROOT,
                                    capture_output=True, text=True, timeout=60)
    ok = run(str(MISSION_DIR / "hover_short.yaml"))
    assert ok.returncode == 0 and "ok (hover_short: 3 robots" in ok.stdout
    r = run(str(bad))
    assert r.returncode == 2 and "payload.mass_kg: must be > 0, got -1" in r.stderr
    assert "Traceback" not in r.stderr


def test_swarm_500_design_keeps_every_slot_where_its_robot_starts():
    """The flight stacks' formation design caps a cable's lean at r / L = 0.8 and hangs every
    cable from one hook: swarm_500's cables must be long enough for its 29 m disc, else the
    designed slots collapse onto one ring (8 m cables: 476 of 500 on a 6.4 m ring, 0.05 m apart)."""
    import warnings

    from flightstack.control.design import formation_design
    from sim.airframe import load_airframe
    from sim.bodies import payload_anchors_local_m, payload_hook_local_m, robot_start_positions
    m = load_mission(MISSION_DIR / "swarm_500.yaml")
    d = formation_design(m, 1.0, 1.0)
    start = m.robot_start_positions()
    assert d.radius_m == pytest.approx(np.linalg.norm(start[:, :2], axis=1))        # no slot clamped
    xy = np.stack([d.radius_m * np.cos(d.azimuth_rad), d.radius_m * np.sin(d.azimuth_rad)], axis=1)
    gap = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(m.robot_count) * 1e9
    af = load_airframe("quadrotor")
    assert gap.min() > 2 * af.collision_radius_m + 0.5
    anchors = payload_anchors_local_m(m.payload, start[:, :2])                          # truth: one hook, too
    assert np.allclose(anchors, payload_hook_local_m(m.payload))
    with warnings.catch_warnings():
        warnings.simplefilter("error")                                                   # no start astride an edge
        st = robot_start_positions(m.world_truth(), af)
    assert st[:, 2] == pytest.approx(np.full(500, 0.16))                                 # all on the ground


def test_each_node_rests_at_its_own_design_radius_on_a_disc_and_at_the_mean_on_a_ring():
    """The node-centre spring of the dissipative law: on swarm_500's disc every node's rest length
    is its own design node radius (inner nodes short, outer long: one shared mean drove the disc
    onto one ring); on a ring, even one spread to fit uncertain cables, the shared mean is kept,
    and the law gets it."""
    from flightstack.control.design import formation_design
    from flightstack.control.dissipative import DissipativeController
    from flightstack.plan import build_plan
    m = load_mission(MISSION_DIR / "swarm_500.yaml")
    d = formation_design(m, 1.0, 1.0)
    assert np.array_equal(d.node_centre_rest_m, d.node_radius_m)          # nominal cables: own = shared
    assert d.node_centre_rest_m.min() < 0.1 * d.l_i00_m and d.node_centre_rest_m.max() > 1.4 * d.l_i00_m
    ring = load_mission(MISSION_DIR / "campaigns" / "fig5_base.yaml")
    plan = build_plan(ring, 3)
    assert np.all(plan.design.node_centre_rest_m == plan.design.l_i00_m)
    law = DissipativeController(ring, 3, plan.design)
    assert float(law.params["l_i00_m"]) == plan.design.l_i00_m
    spread = build_plan(load_mission(MISSION_DIR / "uncertain_cables.yaml"), 2).design     # starts 1.8-2.7 m
    assert np.ptp(spread.node_radius_m) > 1.0 and np.all(spread.node_centre_rest_m == spread.l_i00_m)
