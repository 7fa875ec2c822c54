"""Start-up cost cuts for large swarms: the memoised O(N^2) design numbers stay exact."""
from __future__ import annotations

import numpy as np

import flightstack.control.design as design_mod
from flightstack.plan import build_plan
from mission.loader import parse_mission


def _mission(n=12, cable=2.5):
    return parse_mission({"name": "t", "payload": {"mass_kg": 3.0}, "robots": {"count": n, "ring_radius_m": 2.0,
                          "defaults": {"cable_length_m": cable}}})


def test_rest_length_memo_returns_the_solved_value_and_keys_on_every_input():
    rng = np.random.default_rng(3)
    q, xy = rng.normal(size=(30, 2)), rng.normal(size=(30, 2))
    args = (q, np.zeros(2), 0.7, 2.0, 1.1, 1.5, xy)
    solved = design_mod._solve_rest_length(*args)
    assert design_mod._uniform_rest_length(*args) == solved == design_mod._uniform_rest_length(*args)
    assert design_mod._uniform_rest_length(q, np.zeros(2), 0.9, 2.0, 1.1, 1.5, xy) == \
        design_mod._solve_rest_length(q, np.zeros(2), 0.9, 2.0, 1.1, 1.5, xy) != solved     # k_ij in the key
    q2 = q.copy()
    q2[4, 1] += 1e-12                                   # one bit of one row: recomputed
    assert design_mod._uniform_rest_length(q2, *args[1:]) == design_mod._solve_rest_length(q2, *args[1:])


def test_plans_agree_with_an_unmemoised_design_and_follow_an_edited_mission(monkeypatch):
    m = _mission()
    memo = [build_plan(m, k).design for k in (1, 7)]
    monkeypatch.setattr(design_mod, "_uniform_rest_length", design_mod._solve_rest_length)
    fresh = build_plan(m, 7).design
    assert memo[0].l_ij0_m == memo[1].l_ij0_m == fresh.l_ij0_m > 0
    monkeypatch.undo()
    m.robots.defaults.cable_length_m = 3.0               # an edited mission: new inputs, new numbers
    edited = build_plan(m, 1).design
    assert np.all(edited.cable_length_m == 3.0) and edited.l_ij0_m != memo[0].l_ij0_m


def test_spacing_is_the_nearest_designed_neighbour_distance():
    d = build_plan(_mission(n=12), 1).design
    # 12 robots on a 2 m ring: chord 2 * 2 * sin(pi / 12); one robot: 0
    assert abs(design_mod.nearest_spacing_m(d.radius_m, d.azimuth_rad) - 4.0 * np.sin(np.pi / 12)) < 1e-9
    assert design_mod.nearest_spacing_m(np.array([2.0]), np.array([0.3])) == 0.0
