"""What a robot is told (nominal values, its own planned actions) versus what the world is
(`truth:` overrides, fault events): the schema keys, Mission.robot_view / world_truth, that a
flight stack is built from the view only, and that two missions differing only in truth give
the stacks identical inputs and outputs until the physics differs."""
from __future__ import annotations

import ast
import copy
from pathlib import Path

import numpy as np
import pytest

from flightstack.plan import build_plan
from mission import MISSION_DIR
from mission.loader import MissionError, parse_mission, read_yaml
from mission.schema import Mission
from swarmlift.fly import fly, memory_link_agent

ROOT = Path(__file__).resolve().parents[1]

BASE = {
    "name": "truth", "frame": "ENU", "duration_s": 60,
    "payload": {"mass_kg": 2.0, "size_m": [0.25, 0.25, 0.15]},
    "robots": {"defaults": {"cable_length_m": 2.02},
               "list": [{"start_m": [1.2, 0.0, 0.0]}, {"start_m": [-0.6, 1.04, 0.0], "counterweight_kg": 0.3},
                        {"start_m": [-0.6, -1.04, 0.0], "attached": False}]},
    "events": [{"type": "release", "t_s": 20.0, "robot": 1}, {"type": "join", "t_s": 10.0, "robot": 3},
               {"type": "motor_failure", "t_s": 30.0, "robot": 2}],
    "goals": [{"type": "lift", "altitude_m": 2.0}],
}
TRUTH = {"payload": {"truth": {"mass_kg": 2.6}},
         "robots": [{"truth": {"cable_length_m": 2.3, "thrust_scale": 0.9}}, {"truth": {"counterweight_kg": 0.5}},
                    {"truth": {"cable_length_m": 1.9}}]}


def with_truth(base: dict) -> dict:
    d = copy.deepcopy(base)
    d["payload"].update(TRUTH["payload"])
    for r, t in zip(d["robots"]["list"], TRUTH["robots"]):
        r.update(copy.deepcopy(t))
    return d


def test_truth_keys_parse_and_fold_into_the_world():
    m = parse_mission(with_truth(BASE))
    assert m.has_truth and not parse_mission(BASE).has_truth
    assert m.robot(1).cable_length_m == 2.02 and m.robot(1).truth.cable_length_m == 2.3   # told vs world
    w = m.world_truth()
    assert not w.has_truth and w.world_truth() is w
    assert [w.robot(k).cable_length_m for k in (1, 2, 3)] == [2.3, 2.02, 1.9]
    assert [w.robot(k).thrust_scale for k in (1, 2, 3)] == [0.9, 1.0, 1.0]
    assert [w.robot(k).counterweight_kg for k in (1, 2, 3)] == [0.0, 0.5, 0.0]
    assert w.payload.mass_kg == 2.6 and m.payload.mass_kg == 2.0
    assert np.array_equal(w.robot_start_positions(), m.robot_start_positions())
    assert len(w.events) == 3


def test_defaults_truth_applies_to_every_robot_and_entries_override_it_field_by_field():
    d = copy.deepcopy(BASE)
    d["robots"]["defaults"]["truth"] = {"cable_length_m": 2.2, "thrust_scale": 0.95}
    d["robots"]["list"][1]["truth"] = {"thrust_scale": 1.1}
    w = parse_mission(d).world_truth()
    assert [w.robot(k).cable_length_m for k in (1, 2, 3)] == [2.2, 2.2, 2.2]
    assert [w.robot(k).thrust_scale for k in (1, 2, 3)] == [0.95, 1.1, 0.95]
    c = parse_mission({**BASE, "events": [], "robots": {"count": 3, "ring_radius_m": 1.2, "defaults": {
        "cable_length_m": 2.02, "truth": {"cable_length_m": 2.5}}}})
    assert c.world_truth().robot(3).cable_length_m == 2.5 and c.robot_view(2).robot(3).cable_length_m == 2.02
    # the ring radius default (0.6 x robot 1's NOMINAL cable) is the same in the world and in every view
    assert np.array_equal(c.world_truth().robot_start_positions(), c.robot_view(2).robot_start_positions())


@pytest.mark.parametrize("truth, field", [
    ({"cable_length_m": -1.0}, "robots.list[0].truth.cable_length_m"),
    ({"thrust_scale": 0.0}, "robots.list[0].truth.thrust_scale"),
    ({"counterweight_kg": 30.0}, "robots.list[0].truth.counterweight_kg"),
    ({"cable_lenght_m": 2.0}, "robots.list[0].truth.cable_lenght_m"),
])
def test_bad_robot_truth_is_refused_in_one_line_naming_the_field(truth, field):
    d = copy.deepcopy(BASE)
    d["robots"]["list"][0]["truth"] = truth
    with pytest.raises(MissionError) as err:
        parse_mission(d)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(field), msg


def test_bad_payload_truth_and_a_stretched_true_cable_are_refused():
    d = copy.deepcopy(BASE)
    d["payload"]["truth"] = {"mass_kg": 0.0}
    with pytest.raises(MissionError, match=r"^payload\.truth\.mass_kg: must be > 0, got 0\.0$") as err:
        parse_mission(d)
    assert "\n" not in str(err.value)
    d = copy.deepcopy(BASE)
    d["robots"]["list"][0]["truth"] = {"cable_length_m": 1.0}   # told 2.02; the real cord is 1.0 m
    with pytest.raises(MissionError, match=r"^robots\[1\]\.start_m: .* beyond its 1\.0 m cable"):
        parse_mission(d)


def test_robot_view_strips_truth_others_and_their_events():
    m = parse_mission(with_truth(BASE))
    for k in (1, 2, 3):
        v = m.robot_view(k)
        assert not v.has_truth and v.payload.mass_kg == 2.0 and v.robot_view(k) is v
        own = v.robot(k)
        assert own.model_dump(exclude={"truth"}) == m.robot(k).model_dump(exclude={"truth"})
        for j in {1, 2, 3} - {k}:                      # the others: the swarm's nominal robot
            o = v.robot(j)
            assert (o.cable_length_m, o.thrust_scale, o.counterweight_kg) == (2.02, 1.0, 0.0)
            assert o.start_m == m.robot(j).start_m and o.attached == m.robot(j).attached
        assert [(e.type, e.robot) for e in v.events] == {1: [("release", 1)], 2: [], 3: [("join", 3)]}[k]
    assert m.robot_view(2).robot(2).counterweight_kg == 0.3      # its own nominal counterweight
    with pytest.raises(ValueError, match="robot must be 1..3, got 4"):
        m.robot_view(4)


def _plan_numbers(p):
    d = p.design
    arrays = {f: getattr(d, f) for f in d.__dataclass_fields__}
    return (arrays, p.slot_offset_m.tolist(), dict(p.gains), p.takeoff_alt_m, p.cable_length_m,
            p.nominal_tension_n, p.perception_range_m, p.attached_at_start)


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


def test_missions_differing_only_in_truth_give_identical_plans_built_from_the_view():
    a, b = parse_mission(BASE), parse_mission(with_truth(BASE))
    for k in (1, 2, 3):
        pa, pb = build_plan(a, k), build_plan(b, k)
        assert _same(_plan_numbers(pa), _plan_numbers(pb))
        assert pb.mission.model_dump() == pa.mission.model_dump() == b.robot_view(k).model_dump()
        assert not pb.mission.has_truth and [e.robot for e in pb.mission.events] in ([], [k])
    # the view is what makes them equal: robot 2 is told its own 0.3 kg, robot 1 the nominal 0
    assert build_plan(b, 2).design.mass_kg[1] == 2.6 + 0.3 and build_plan(b, 1).design.mass_kg[1] == 2.6


def test_swarm_wide_design_numbers_agree_on_every_robot_with_different_own_cables():
    """Each robot knows only its own cable: its slot uses it, the node layer and rest lengths use
    the swarm's nominal for every robot, so they agree across the robots' plans."""
    m = parse_mission(read_yaml(MISSION_DIR / "uncertain_cables.yaml", MissionError))
    plans = [build_plan(m, k) for k in (1, 2, 3, 4)]
    for f in ("node_offset_m", "l_ij0_m", "l_i00_m"):
        assert len({getattr(p.design, f) for p in plans}) == 1, f
    for k, p in enumerate(plans, start=1):
        L = m.robot(k).cable_length_m
        assert p.cable_length_m == L and p.design.cable_length_m[k - 1] == L
        assert p.design.vertical_m[k - 1] == pytest.approx(np.sqrt(L ** 2 - p.design_radius_m ** 2))
        assert p.design.robot_altitude_above_payload_m(k - 1) < p.design.node_offset_m   # below the node layer
    assert len({p.slot_offset_m[2] for p in plans}) == 4          # own cables: four different slot heights


FLIGHTSTACK_BANNED = {"truth", "world_truth", "robot_truth", "has_truth", "RobotTruth", "PayloadTruth"}


def test_no_flightstack_module_names_a_truth_field():
    """The flight stack is built from Mission.robot_view (no truth in it); on top of that no module
    of flightstack/ names a truth attribute or type, so none can reach one through plan.mission."""
    offenders = []
    for path in sorted((ROOT / "flightstack").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            name = (node.attr if isinstance(node, ast.Attribute) else node.id if isinstance(node, ast.Name)
                    else node.name if isinstance(node, ast.alias) else None)
            if isinstance(node, ast.alias):
                name = node.name.rsplit(".", 1)[-1]
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in FLIGHTSTACK_BANNED:
                name = node.value                        # getattr(x, "truth")
            if name in FLIGHTSTACK_BANNED:
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}: {name}")
    assert offenders == []
    assert len(list((ROOT / "flightstack").rglob("*.py"))) > 10     # the walk saw the package


def _recording_agents(log: dict):
    """make_agent that records, per robot and control tick, what the stack sees (its own
    telemetry and the sensor frame's load cell) and what it decides (phase, position reference)."""
    class Rec:
        def __init__(self, mission, robot, transport):
            self.a = memory_link_agent(mission, robot, transport)
            self.status, self.k, self.frame = self.a.status, robot, None
            log[robot] = []

        def on_sensors(self, frame):
            self.frame = frame
            self.a.on_sensors(frame)

        def step(self, now_s):
            self.a.step(now_s)
            tel = self.a.link.telemetry
            st = self.a.status
            ten = None if self.frame is None or self.frame.tension is None else self.frame.tension.tension_n
            log[self.k].append((round(now_s, 6), repr((tuple(np.asarray(tel.position_m, float).tolist()), ten,
                                     st.phase.name, None if st.position_ref_m is None else tuple(st.position_ref_m.tolist())))))

        def on_event(self, ev):
            return self.a.on_event(ev)

        def close(self):
            self.a.close()
    return Rec


def test_truth_changes_only_the_physics_the_stacks_see_the_same_until_it_differs():
    """hover_short twice: as written, and with a heavier real payload and longer real cords (the
    robots are told the nominal ones). Until the cables come taut the world is the same, so every
    stack's inputs and outputs are bit-identical; after lift-off they differ (the truth acts)."""
    d = read_yaml(MISSION_DIR / "hover_short.yaml", MissionError)
    d2 = copy.deepcopy(d)
    d2["payload"]["truth"] = {"mass_kg": 2.1}
    d2["robots"]["defaults"]["truth"] = {"cable_length_m": 2.2}
    logs = []
    for dd in (d, d2):
        log: dict = {}
        fly(parse_mission(dd), None, duration_s=12.0, make_agent=_recording_agents(log))
        logs.append(log)
    a, b = logs
    first = min(next((t for t, (x, y) in enumerate(zip(a[k], b[k])) if x != y), len(a[k])) for k in a)
    t_first = a[1][first][0] if first < len(a[1]) else float("inf")
    print(f"first difference at t = {t_first} s")
    assert t_first > 5.0, f"stacks diverged at t = {t_first} s"      # take-off, climb: same world, same stacks
    assert first < len(a[1]) and any(a[k][first:] != b[k][first:] for k in a)   # and the truth does act
    assert "INIT" not in a[1][int(5.0 * 50)][1]                        # the stacks were flying by then
