"""The paper's law (`dissipative_paper`) and the dissipative law's additions, switchable by name:
each switch changes the compiled law's output, the paper's law is the law with all of them off
and matches the paper's equations by hand, bad names are refused in one line, and the tuning
seeds never meet the evaluation seeds."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from flightstack.control import kernels as K
from flightstack.control.dissipative import DissipativeController
from flightstack.control.types import Neighbour, Observation, ReferenceSample
from flightstack.plan import build_plan
from mission.loader import MissionError, parse_mission
from mission.schema import ControllerAdditions
from tests.pointmass import make_mission

ROOT = Path(__file__).resolve().parents[1]
# fig5-like: the j = 0 edge's own gains differ from k_ij, c_ij; the optional terms switched on by gain
GAINS = {"k_ij": 0.7, "c_ij": 0.4, "c_track": 12.0, "tau_hor_s": 2.0, "k_sep": 20.0, "sep_fraction": 1.2,
         "c_sep": 10.0, "follow_speed_m_s": 0.3, "k_bearing": 5.0, "k_radius": 20.0,
         "pull_change_tau_s": 3.0, "unload_inward_ratio": 1.0, "node_drop_floor_m": 2.2,
         "k_payload": 10.0, "radius_nodes_incl": 0.8, "node_rest_map": 1.0}


def _mission(type_="dissipative", additions=None, gains=GAINS):
    c = {"type": type_, "gains": gains}
    if additions is not None:
        c["additions"] = additions
    return make_mission(n=5, mass_kg=6.0, controller=c)


def _wiggle(k: int, j: int, amp: float) -> np.ndarray:
    return amp * np.array([math.sin(0.37 * k + 1.3 * j), math.cos(0.23 * k + 0.7 * j), math.sin(0.11 * k + 2.1 * j)])


def _script(c: DissipativeController):
    """150 steps through rest, lift-off and a carry: the payload perceived off its reference (also
    in altitude) with its own velocity, a neighbour lost for 0.6 s, a fallen robot perceived,
    neighbours within the separation distance, a cable pulling off the nominal share, the robot sunk
    below the payload's altitude, then unloading under a climbing robot."""
    d = c.design
    hh = d.half_height_m
    slots = np.stack([d.radius_m * np.cos(d.azimuth_rad), d.radius_m * np.sin(d.azimuth_rad),
                      hh + d.vertical_m + d.hook_below_m], axis=1)
    steps = []
    for k in range(150):
        t = 1.0 + 0.02 * k
        x_ref = 0.006 * max(0, k - 60)
        z_ref = hh + min(0.01 * max(0, k - 20), 1.0)
        vz = 0.5 if 20 <= k < 120 else 0.0
        vx = 0.3 if k >= 60 else 0.0
        pay_ref = np.array([x_ref, 0.0, z_ref])
        ref = ReferenceSample(t, pay_ref + [0, 0, d.node_offset_m], np.array([vx, 0.0, vz]),
                              np.array([0.05 * math.sin(0.1 * k), 0.0, 0.0]), pay_ref.copy())
        pay = pay_ref + np.array([0.15, -0.1, -0.12]) + _wiggle(k, 9, 0.03)
        nbs = [Neighbour(10 + j, pay + slots[j] + _wiggle(k, j, 0.08), _wiggle(k + 5, j, 0.2))
               for j in range(1, 5) if not (j == 3 and 70 <= k < 100)]
        if 80 <= k < 110:
            nbs.append(Neighbour(90, pay + np.array([0.6, 0.6, -0.05]), np.zeros(3)))       # fallen robot
        unloaded = k >= 130                  # the cable unloads and the robot climbs 0.5 m on it
        sunk = -(float(d.vertical_m[0]) + 0.3) if 112 <= k < 120 else 0.0   # hook 0.3 m below the payload hook
        o = Observation(t, pay + slots[0] + _wiggle(k, 0, 0.1) + [0.0, 0.0, (0.5 if unloaded else 0.0) + sunk],
                        _wiggle(k + 3, 0, 0.3), nbs,
                        None if k % 5 == 2 else pay, np.array([vx + 0.2, -0.1, vz + 0.05]),
                        (np.array([-3.0, 0.5, -12.0]) + _wiggle(k, 7, 1.5)) * (0.4 if unloaded else 1.0), True)
        steps.append((o, ref))
    return steps


def _fly(m) -> np.ndarray:
    c = DissipativeController(m, 1, build_plan(m, 1).design)
    return np.array([c.compute(o, r).acceleration_m_s2 for o, r in _script(c)])


def test_names_agree_schema_kernel_and_docs():
    assert tuple(ControllerAdditions.model_fields) == K.ADDITION_NAMES
    doc = (ROOT / "docs" / "CONTROL.md").read_text()
    table = re.findall(r"^\| `([a-z_]+)` \|", doc.split("### The additions, by name")[1], flags=re.M)
    assert tuple(table) == K.ADDITION_NAMES


@pytest.fixture(scope="module")
def all_on() -> np.ndarray:
    return _fly(_mission())


@pytest.mark.parametrize("name", K.ADDITION_NAMES)
def test_each_addition_switch_changes_the_law_output(name, all_on):
    # radius_nodes builds the nodes its own way, so the floor of the paper's node (low_hook_node)
    # and the mapped rest lengths are compared with radius_nodes off on both sides
    base = {"radius_nodes": False} if name in ("low_hook_node", "mapped_rest_lengths") else {}
    on = _fly(_mission(additions=base)) if base else all_on
    off = _fly(_mission(additions={**base, name: False}))
    diff = float(np.max(np.abs(off - on)))
    assert diff > 1e-3, f"{name}: switching it off changed the setpoints by only {diff:g} m/s^2"


def test_default_additions_are_all_on_and_paper_is_all_off(all_on):
    explicit = _fly(_mission(additions={k: True for k in K.ADDITION_NAMES}))
    assert np.array_equal(explicit, all_on)
    paper = _fly(_mission("dissipative_paper"))
    none = _fly(_mission(additions={k: False for k in K.ADDITION_NAMES}))
    assert np.array_equal(paper, none)          # dissipative_paper = dissipative with every addition off
    assert not np.allclose(paper, all_on)
    c = DissipativeController(_mission("dissipative_paper"), 1, build_plan(_mission("dissipative_paper"), 1).design)
    assert not any(bool(c.additions[k]) for k in K.ADDITION_NAMES)


def test_paper_law_by_hand():
    """Robot 1 of 2, one neighbour, hanging payload: a = a_exp + (h_1 + h_2)/m_i with the paper's
    k_d, q_i from the perceived 3-D payload, the same k_ij, c_ij on the centre edge, dq from the
    perceived payload velocity, no feed-forward, no integrals - computed here without the kernel."""
    gains = {"k_ij": 3.0, "c_ij": 2.0, "k_i": 20.0, "c_i": 10.0, "f_c": 4.0, "k_track": 50.0, "c_track": 40.0}
    m = make_mission(n=2, mass_kg=2.0, cable_m=2.0, ring_m=1.0,
                     controller={"type": "dissipative_paper", "hook_below_robot_m": 0.0, "gains": gains,
                                 "tilt_max_deg": 80.0})
    c = DissipativeController(m, 1, build_plan(m, 1).design)
    d = c.design
    hh = d.half_height_m
    pay_c = np.array([0.1, -0.05, 1.0 - hh])             # perceived payload centre: hook at z 1.0 (+ x, y)
    pay_v = np.array([0.2, 0.0, -0.1])
    p_ref = np.array([0.0, 0.0, 1.1 - hh])               # reference 0.1 m higher than perceived
    q0 = p_ref + [0, 0, d.node_offset_m]
    dq0 = np.array([0.1, 0.0, 0.05])
    ref = ReferenceSample(0.0, q0, dq0, np.array([0.3, 0.0, 0.0]), p_ref)
    x1, v1 = np.array([1.1, 0.2, 2.6]), np.array([0.1, 0.3, -0.2])
    x2, v2 = np.array([-0.9, -0.1, 2.5]), np.array([0.0, -0.2, 0.1])
    o = Observation(0.0, x1, v1, [Neighbour(7, x2, v2)], pay_c, pay_v, np.array([-4.0, 1.0, -9.0]), True)
    out = c.compute(o, ref)

    hook = pay_c + [0, 0, hh]
    h_c, dh_c = q0[2], dq0[2]

    def node(x, v):
        s = (h_c - x[2]) / (x[2] - hook[2])
        ds = ((dh_c - v[2]) * (x[2] - hook[2]) - (h_c - x[2]) * (v[2] - pay_v[2])) / (x[2] - hook[2]) ** 2
        return x + s * (x - hook), v + ds * (x - hook) + s * (v - pay_v)

    q1, dq1 = node(x1, v1)
    q2, dq2 = node(x2, v2)
    k_d = (hook[2] - x1[2]) / (hook[2] - h_c)
    hor = np.array([1.0, 1.0, 0.0])
    f = np.zeros(3)
    for qj, dqj, l0 in ((q2, dq2, d.l_ij0_m), (q0, dq0, d.l_i00_m)):      # j = 1 neighbour, j = 0 centre
        e = q1 - qj
        lij = np.linalg.norm(e)
        f -= k_d * gains["k_ij"] * (1 - l0 / lij) * e * hor
        f -= k_d * gains["c_ij"] * (e @ (dq1 - dqj)) / lij ** 2 * e * hor
    e = q1 - x1
    li = np.linalg.norm(e)
    f += gains["k_i"] * (1 - d.l_i0_m[0] / li) * e + gains["c_i"] / li ** 2 * (e @ (dq1 - v1)) * e
    f -= k_d * gains["f_c"] * (dq1 - dq0) * hor
    a = ref.q0_acc_m_s2 + f / d.mass_kg[0]
    assert not out.terms["saturated"]
    assert np.allclose(out.acceleration_m_s2, a, rtol=1e-9, atol=1e-12)
    assert out.terms["m_eff"] == d.mass_kg[0] and np.all(out.terms["tension_ff"] == 0.0)


def test_unknown_addition_refused_in_one_line():
    with pytest.raises(MissionError) as err:
        _mission(additions={"centre_integrl": False})
    msg = str(err.value)
    assert "centre_integrl" in msg and "additions" in msg and len(msg.strip().splitlines()) == 1, msg
    with pytest.raises(MissionError) as err:
        _mission(additions={"centre_integral": "no"})
    assert "centre_integral" in str(err.value)
    with pytest.raises(MissionError) as err:
        _mission("dissipative_paper", additions={"centre_integral": False})
    assert "dissipative_paper" in str(err.value) and len(str(err.value).strip().splitlines()) == 1


def test_grid_methods_name_variants_and_refuse_unknown_ones(tmp_path):
    from swarmlift.campaign.grid import GridError, build_mission, expand, load_grid, parse_grid
    g = load_grid(ROOT / "mission/campaigns/ablation.yaml")
    specs = expand(g)
    assert len(specs) == 28 and len({s.seed for s in specs}) == 2
    by = {s.key: build_mission(s) for s in specs}
    m = by["nominal/nominal/dissipative-no_tension_admittance/0"]
    assert m.controller.type == "dissipative" and not m.controller.additions.tension_admittance
    assert m.controller.additions.centre_integral
    assert by["nominal/nominal/dissipative_paper/0"].controller.type == "dissipative_paper"
    base = {"name": "x", "base_mission_file": str(ROOT / "mission/campaigns/fig5_base.yaml"),
            "factors": {"f": {"levels": [{"label": "a"}]}}}
    g2 = parse_grid(dict(base, methods=[{"name": "lead_bare", "type": "payload_leader",
                                         "additions": {"effective_mass": False}}, "formation-no_centre_integral"]))
    ms = [build_mission(s) for s in expand(g2)]
    assert ms[0].controller.type == "payload_leader" and not ms[0].controller.additions.effective_mass
    assert ms[1].controller.type == "formation" and not ms[1].controller.additions.centre_integral
    # a method's own (tuned) gains go over the base's controller.gains, for that method only
    g3 = parse_grid(dict(base, methods=[{"name": "paper_tuned", "type": "dissipative_paper", "gains": {"k_ij": 2.5}},
                                        "dissipative_paper"]))
    by3 = {s.method: build_mission(s) for s in expand(g3) if s.repeat == 0}
    tuned, plain = by3["paper_tuned"], by3["dissipative_paper"]
    assert tuned.controller.gains.k_ij == 2.5 and plain.controller.gains.k_ij != 2.5
    assert tuned.controller.gains.c_ij == plain.controller.gains.c_ij
    with pytest.raises(GridError, match="gains must map"):
        parse_grid(dict(base, methods=[{"name": "p", "type": "dissipative_paper", "gains": {"k_ij": "big"}}]))
    for bad, words in (("dissipative-no_foo", "unknown addition 'foo'"),
                       ("formation-no_separation", "does not apply to formation"),
                       ("dissipative_paper-no_centre_integral", "does not apply to dissipative_paper"),
                       ("dissipativ", "unknown method")):
        with pytest.raises(GridError) as err:
            parse_grid(dict(base, methods=[bad]))
        assert words in str(err.value) and len(str(err.value).splitlines()) == 1


def test_tuning_seeds_are_disjoint_from_the_evaluation_seeds():
    from swarmlift.campaign.grid import load_grid, parse_grid, run_seed
    from swarmlift.campaign.tune import evaluation_seeds, trial_gains, tuning_seeds
    g = load_grid(ROOT / "mission/campaigns/fig5_quick.yaml")
    seeds = tuning_seeds(g, 6)
    assert len(set(seeds)) == 6 and not set(seeds) & evaluation_seeds(g)
    assert {run_seed(g.seed, f, lv["label"], 0) for f, lvs in g.factors.items() for lv in lvs} <= evaluation_seeds(g)
    # a grid whose evaluation run hashes exactly like the first tuning candidate: that candidate is skipped
    trap = parse_grid({"name": "trap", "base_mission_file": str(ROOT / "mission/campaigns/fig5_base.yaml"),
                       "seed": g.seed, "repeats": 1, "factors": {"tuning": {"levels": [{"label": "flight-0"}]}}})
    first = run_seed(g.seed, "tuning", "flight-0", 0)
    assert first in evaluation_seeds(trap)
    s2 = tuning_seeds(trap, 2)
    assert first not in s2 and len(s2) == 2
    # the same budget for every method, trial 0 = today's gains, reproducible draws
    t1 = trial_gains("formation", "formation", {"k_c": 0.5, "c_c": 0.25, "k_t": 8.0, "c_t": 3.96}, 4, 0)
    assert len(t1) == 4 and t1[0]["k_t"] == 8.0 and t1 == trial_gains("formation", "formation", t1[0], 4, 0)


def test_ablation_table_compares_every_variant_with_dissipative(tmp_path):
    from swarmlift.campaign.ablation import ablation_table
    from swarmlift.campaign.grid import expand, load_grid
    from swarmlift.campaign.runner import run_campaign
    from swarmlift.campaign.synthetic import synthetic_run
    specs = expand(load_grid(ROOT / "mission/campaigns/ablation.yaml"))
    run_campaign(specs, tmp_path / "runs.csv", run_fn=synthetic_run, workers=0, progress=False)
    rows = [ln for ln in ablation_table(tmp_path / "runs.csv").splitlines()[2:]]
    assert len(rows) == 28
    ref = [ln for ln in rows if "| nominal/nominal | dissipative |" in ln]
    var = [ln for ln in rows if "| nominal/nominal | dissipative-no_member_filter |" in ln]
    assert ref[0].endswith("| 1.00x |") and var[0].endswith("| 1.50x |")     # synthetic: 1.5 m vs 1 m
