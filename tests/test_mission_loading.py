"""The one loading path for YAML files (missions, campaign grids, airframes): hostile or broken
bytes are refused with one line naming the file and place, within a small time and memory budget."""
from __future__ import annotations

import resource
import time

import pytest

from mission import MISSION_DIR
from mission.loader import (MAX_DEPTH, MAX_FILE_BYTES, MissionError, decode_text, load_mission, parse_yaml,
                            read_yaml)

LAUGHS = "".join(f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9) if i else 'x, x, x, x, x, x, x, x, x'}]\n"
                 for i in range(7))


def _refusal(text: str) -> str:
    with pytest.raises(MissionError) as exc:
        parse_yaml(text, "m.yaml")
    msg = str(exc.value)
    assert msg.startswith("m.yaml: ") and "\n" not in msg
    return msg


@pytest.mark.parametrize("text, words", [
    ("seed: 1\nseed: 2\n", ["line 2, column 1", "duplicate key 'seed' (first at line 1)"]),
    ("duration_s: .nan\n", ["line 1, column 13", "finite"]),
    ("start_m: [0, 0, -.inf]\n", ["finite"]),
    ("seed: " + "9" * 40 + "\n", ["integer of 40 digits"]),
    ("seed: " + "9" * 5000 + "\n", ["5000 characters"]),
    ("name: " + "x" * 100_000 + "\n", ["100000 characters"]),
    ("a: " + "[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1) + "\n", [f"deeper than {MAX_DEPTH}"]),
    ("a: " + "[" * 200_000 + "]" * 200_000 + "\n", [f"deeper than {MAX_DEPTH}"]),
    ("a: " + "{b: " * 50 + "1" + "}" * 50 + "\n", [f"deeper than {MAX_DEPTH}"]),
    (LAUGHS, ["once aliases are expanded"]),
    ("a: [1, 2\n", ["not valid YAML", "line 2"]),
])
def test_hostile_yaml_is_refused_in_one_line(text, words):
    t0, rss0 = time.process_time(), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    msg = _refusal(text)
    for w in words:
        assert w in msg, msg
    assert time.process_time() - t0 < 5.0
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 200 * 1024   # KiB: < 200 MB


def test_laughs_without_the_limit_would_be_huge():
    """The alias bomb above really is one: 9^7 leaves once expanded (so the refusal is earned)."""
    import yaml
    node = yaml.compose(LAUGHS, Loader=yaml.SafeLoader)
    from mission.loader import _expanded_nodes
    assert _expanded_nodes(node, {}) > 9 ** 7


@pytest.mark.parametrize("raw, words", [
    (b"seed: 1  # caf\xe9\n", ["not UTF-8", "byte 0xe9 at offset 14", "line 1"]),
    ("seed: 1\n".encode("utf-16"), ["not UTF-8", "byte 0xff at offset 0"]),
    (b"seed: 1\n\x00\x01\x02", ["NUL character"]),
    (b"#" * (MAX_FILE_BYTES + 1), [f"larger than the {MAX_FILE_BYTES} bytes"]),
])
def test_bytes_that_are_not_text_are_refused(raw, words):
    with pytest.raises(MissionError) as exc:
        decode_text(raw, "m.yaml")
    for w in words:
        assert w in str(exc.value), str(exc.value)


def test_utf8_bom_and_plain_values_load():
    assert parse_yaml(decode_text(b"\xef\xbb\xbfseed: 3\nname: caf\xc3\xa9\n", "m.yaml"), "m.yaml") == \
        {"seed": 3, "name": "caf\u00e9"}
    assert parse_yaml("a: &p [1.5, 2]\nb: *p\n", "m.yaml") == {"a": [1.5, 2], "b": [1.5, 2]}   # small aliases are fine
    assert parse_yaml("", "m.yaml") is None


def test_every_shipped_file_loads_through_the_one_path():
    files = sorted(MISSION_DIR.glob("*.yaml")) + sorted((MISSION_DIR / "campaigns").glob("*.yaml"))
    assert len(files) >= 10
    for f in files:
        assert isinstance(read_yaml(f), dict), f
    for f in MISSION_DIR.glob("*.yaml"):
        assert load_mission(f).robot_count >= 1


def test_mission_files_with_bad_bytes_are_refused_by_load_mission(tmp_path):
    good = (MISSION_DIR / "hover_short.yaml").read_bytes()
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(good.replace(b"\n", b" # \xff\n", 1))
    with pytest.raises(MissionError, match=r"bad\.yaml: not UTF-8 text \(byte 0xff"):
        load_mission(bad)
    dup = tmp_path / "dup.yaml"
    dup.write_bytes(good + b"\nseed: 4\nseed: 5\n")
    with pytest.raises(MissionError, match="duplicate key 'seed'"):
        load_mission(dup)


def test_airframes_use_the_same_path(tmp_path, monkeypatch):
    from sim import airframe
    (tmp_path / "twin.yaml").write_text("mass_kg: 1.0\nmass_kg: 2.0\n")
    monkeypatch.setattr(airframe, "URDF_DIR", tmp_path)
    with pytest.raises(ValueError, match="duplicate key 'mass_kg'"):
        airframe.load_airframe.__wrapped__("twin")


# --- cross-field checks: physically impossible or meaningless missions ----------------------------
import copy  # noqa: E402

import yaml  # noqa: E402

from mission.loader import parse_mission  # noqa: E402

_BASE = yaml.safe_load((MISSION_DIR / "carry_short.yaml").read_text())


def _mission_error(**edits) -> str:
    d = copy.deepcopy(_BASE)
    for path, value in edits.items():
        node = d
        *head, last = path.split("__")
        for part in head:
            node = node.setdefault(part, {})
        node[last] = value
    with pytest.raises(MissionError) as exc:
        parse_mission(d)
    return str(exc.value)


@pytest.mark.parametrize("edits, line", [
    ({"autopilot_rate_hz": 600.0}, "autopilot_rate_hz: must be <= physics_rate_hz (500), got 600"),
    ({"autopilot_rate_hz": 300.0}, "autopilot_rate_hz: physics_rate_hz (500) must be a whole multiple of it, got 300"),
    ({"autopilot_rate_hz": 125.0}, None),
    ({"controller__control_rate_hz": 300.0}, "controller.control_rate_hz: must be <= autopilot_rate_hz (250), got 300"),
    ({"controller__control_rate_hz": 30.0}, "controller.control_rate_hz: physics_rate_hz (500) must be a whole multiple of it, got 30"),
    ({"sensors__rate_hz": 100.0}, "sensors.rate_hz: must be <= controller.control_rate_hz (50), got 100"),
    ({"sensors__lidar_fov_deg": [-1000.0, 1000.0]}, "sensors.lidar_fov_deg: must be [from, to] with -90 <= from < to <= 90"),
    ({"world__gravity_m_s2": 1e308}, "world.gravity_m_s2: must be <= 30"),
    ({"goals": [{"type": "goto", "position_m": [1.0, 0.0, -2.0]}]}, "goals[0].position_m: below ground"),
    ({"robots__ring_radius_m": 0.1}, "m from robot"),
    ({"robots__ring_radius_m": 9.0}, "beyond its"),
    ({"robots__defaults__attached": "yes"}, "robots.defaults.attached: must be a valid boolean"),
    ({"robots__defaults__attached": 1}, "robots.defaults.attached: must be a valid boolean"),
    ({"name": "../../escape"}, "name: must not contain '/'"),
    ({"name": "a\x00b"}, "name: must not contain '\\x00'"),
    ({"name": ".hidden"}, "name: must not start with '.'"),
    ({"name": "x" * 129}, "name: String should have at most 128 characters"),
])
def test_impossible_missions_are_refused_naming_the_field(edits, line):
    if line is None:                      # a legal edit (control every 10 steps, autopilot every 4)
        d = copy.deepcopy(_BASE)
        d.update(edits)
        assert parse_mission(d).autopilot_rate_hz == edits["autopilot_rate_hz"]
        return
    msg = _mission_error(**edits)
    assert line in msg, msg


def test_robot_below_ground_and_nan_from_a_dict_are_refused():
    d = copy.deepcopy(_BASE)
    d["robots"] = {"list": [{"start_m": [0.0, 1.0, -0.5]}, {"start_m": [1.0, 0.0, 0.0]}, {"start_m": [-1.0, 0.0, 0.0]}]}
    with pytest.raises(MissionError, match=r"robots\[1\]\.start_m: below ground"):
        parse_mission(d)
    d = copy.deepcopy(_BASE)
    d["duration_s"] = float("nan")
    with pytest.raises(MissionError, match="duration_s: must be a finite number, got nan"):
        parse_mission(d)


def test_a_written_mission_parses_back_to_the_same_robots():
    """mission.json (fly's report) of a mission with a robot list and a default radio link:
    parsed back, every robot keeps the default link and its own values. A plain dump writes an
    entry's unset link_model as null, which overrides the default (the link became perfect)."""
    import json
    d = copy.deepcopy(_BASE)
    d["robots"] = {"count": 3, "ring_radius_m": 1.2,
                   "defaults": {"cable_length_m": 2.02, "link_model": {"loss": 0.05, "latency_s": 0.04}},
                   "list": [{}, {"cable_length_m": 2.5}, {"truth": {"cable_length_m": 1.9}}]}
    m = parse_mission(d)
    back = parse_mission(json.loads(m.resolved_json()))
    for k in (1, 2, 3):
        assert back.robot(k) == m.robot(k), k
        assert back.robot(k).link_model.loss == 0.05 and back.robot(k).link_model.latency_s == 0.04
    assert back.robot(2).cable_length_m == 2.5 and back.robot_truth(3).cable_length_m == 1.9
    plain = parse_mission(json.loads(m.model_dump_json(by_alias=True)))
    assert plain.robot(1).link_model is None          # the bug this guards against
