"""Property test of mission loading (issue 17): the shipped missions, mutated by hypothesis (wrong
types, out-of-range and non-finite numbers, huge strings, deleted / duplicated keys, nested junk,
damaged bytes), either load as a finite, physically possible mission or are refused with the
project's MissionError, one line per problem naming a field; never another exception, and each
within a small time and memory budget. Deterministic (derandomized, no example database)."""
from __future__ import annotations

import copy
import math
import re
import resource
import time

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission import MISSION_DIR
from mission.loader import MissionError, decode_text, parse_mission, parse_yaml
from mission.schema import MIN_START_SEPARATION_M, Mission

BASES = {p.stem: yaml.safe_load(p.read_text()) for p in sorted(MISSION_DIR.glob("*.yaml"))
         if p.stem != "swarm_500"}           # 500 robots: same code paths, 10x the time per example
SETTINGS = settings(max_examples=200, derandomize=True, database=None, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
TIME_BUDGET_S = 2.0           # CPU seconds per example (typical: a few ms)
MEMORY_BUDGET_KB = 300 * 1024  # peak RSS growth over the whole test
# a problem line: "field.path[3].x: message" (or "file: ..." for file-level refusals)
LINE = re.compile(r"^(\(top level\)|[A-Za-z_][\w]*(\[\d+\])*(\.[A-Za-z_][\w]*(\[\d+\])*)*|m\.yaml): \S")

junk_scalar = st.one_of(
    st.none(), st.booleans(), st.integers(), st.integers(min_value=-10**40, max_value=10**40),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0, -1, 1e308, -1e308, 1e-308, 2**63, 0.5]),
    st.text(max_size=20), st.text(min_size=4000, max_size=6000, alphabet="ab/\\.\x00 "),
    st.sampled_from(["yes", "no", "on", "NaN", "../../x", "udpin://h:0", "", "1e999"]))
junk = st.recursive(junk_scalar, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                         st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                    max_leaves=12)


def _paths(node, prefix=()):
    """Every (container path, key) in the tree, so a mutation can hit any value."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield prefix, k
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield prefix, i
            yield from _paths(v, prefix + (i,))


def _get(node, path):
    for p in path:
        node = node[p]
    return node


@st.composite
def mutated(draw):
    name = draw(st.sampled_from(sorted(BASES)))
    d = copy.deepcopy(BASES[name])
    for _ in range(draw(st.integers(1, 4))):
        paths = list(_paths(d))
        if not paths:
            break
        parent_path, key = draw(st.sampled_from(paths))
        parent = _get(d, parent_path)
        op = draw(st.sampled_from(["junk", "delete", "scale", "nest", "dup_list", "nudge"]))
        if op == "nudge" and isinstance(parent[key], float):           # a plausible edit: often still valid
            parent[key] = parent[key] * draw(st.floats(0.9, 1.1))
        elif op == "delete":
            del parent[key]
        elif op == "scale" and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * draw(st.sampled_from([-1, 0, 1e6, -1e12, 1e300, math.nan, math.inf]))
        elif op == "nest":
            v = draw(junk)
            for _ in range(draw(st.integers(1, 60))):
                v = [v]
            parent[key] = v
        elif op == "dup_list" and isinstance(parent[key], list):
            parent[key] = parent[key] * draw(st.integers(2, 50))
        else:
            parent[key] = draw(junk)
    return name, d


def _assert_possible(m: Mission) -> None:
    """What a loaded mission promises the simulator and the flight stacks."""
    def finite(x):
        if isinstance(x, dict):
            return all(finite(v) for v in x.values())
        if isinstance(x, (list, tuple)):
            return all(finite(v) for v in x)
        return not isinstance(x, float) or math.isfinite(x)
    assert finite(m.model_dump())
    assert 1 <= m.robot_count <= 2000 and m.duration_s > 0
    assert m.physics_rate_hz >= m.autopilot_rate_hz >= m.controller.control_rate_hz
    assert 0 < m.world.gravity_m_s2 <= 30 and m.payload.mass_kg > 0
    pos = m.robot_start_positions()
    assert (pos[:, 2] >= 0).all() and abs(pos).max() <= 1e5 + 1e3
    if len(pos) > 1:
        import numpy as np
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(len(pos)) * 1e9
        assert d.min() >= MIN_START_SEPARATION_M
    lo, hi = m.sensors.lidar_fov_deg
    assert -90 <= lo < hi <= 90
    for k in range(1, m.robot_count + 1):
        assert m.robot(k).airframe == "quadrotor"


def _check(load, counts: dict) -> None:
    t0 = time.process_time()
    try:
        m = load()
    except MissionError as err:
        lines = str(err).splitlines()
        assert lines, "an empty refusal"
        for line in lines:
            assert LINE.match(line), f"a refusal line that names no field: {line!r}"
        counts["refused"] += 1
    else:
        _assert_possible(m)
        counts["loaded"] += 1
    assert time.process_time() - t0 < TIME_BUDGET_S


RSS0 = [None]


def _memory_ok():
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if RSS0[0] is None:
        RSS0[0] = rss
    assert rss - RSS0[0] < MEMORY_BUDGET_KB


def test_mutated_mission_mappings_load_or_are_refused_naming_a_field():
    counts = {"loaded": 0, "refused": 0}

    @SETTINGS
    @given(mutated())
    def check(case):
        _check(lambda: parse_mission(case[1], "m.yaml"), counts)
        _memory_ok()
    check()
    # both outcomes really happen; the mix depends on what the suite imported before (Hypothesis
    # also draws literals from the loaded modules): 13 / 200 load alone, 8 / 200 in the full suite
    assert counts["loaded"] >= 5 and counts["refused"] >= 100, counts


@st.composite
def mutated_text(draw):
    _, d = draw(mutated())
    try:
        text = yaml.safe_dump(d, sort_keys=False, allow_unicode=True, width=10**9)
    except (yaml.YAMLError, RecursionError):
        text = "name: x\n"
    lines = text.split("\n")
    for _ in range(draw(st.integers(0, 3))):
        op = draw(st.sampled_from(["dup", "cut", "bytes", "alias", "indent"]))
        lines = lines or [""]
        i = draw(st.integers(0, max(0, len(lines) - 1)))
        if op == "dup":                                     # a duplicated key (or list entry)
            lines.insert(i, lines[i])
        elif op == "cut":                                   # a truncated file
            lines = lines[:i]
        elif op == "indent":
            lines[i] = "  " + lines[i]
        elif op == "alias":
            lines.insert(i, "x: &a [1, 2]\ny: *a")
        else:
            pos = draw(st.integers(0, len(lines[i]))) if lines else 0
            if lines:
                lines[i] = lines[i][:pos] + draw(st.sampled_from(["\x00", "\ufffd", "\t", ": ", "- ", "{", "&a", "*b"])) \
                    + lines[i][pos:]
    raw = "\n".join(lines).encode("utf-8")
    if draw(st.booleans()):
        k = draw(st.integers(0, len(raw)))
        raw = raw[:k] + draw(st.binary(min_size=1, max_size=8)) + raw[k:]     # stray bytes
    return raw


def test_damaged_mission_files_load_or_are_refused_in_one_line_each():
    counts = {"loaded": 0, "refused": 0}

    @SETTINGS
    @given(mutated_text())
    def check(raw):
        _check(lambda: parse_mission(parse_yaml(decode_text(raw, "m.yaml"), "m.yaml"), "m.yaml"), counts)
        _memory_ok()
    check()
    assert counts["loaded"] >= 5 and counts["refused"] >= 100, counts


def test_the_bases_themselves_are_possible():
    for name, d in BASES.items():
        _assert_possible(parse_mission(copy.deepcopy(d), name))
