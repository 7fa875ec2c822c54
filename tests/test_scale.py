"""Start-up cost cuts for large swarms: the memoised formation design stays exact."""
from __future__ import annotations

import numpy as np

from flightstack.control.design import _compute_design, formation_design
from flightstack.plan import build_plan
from mission.loader import parse_mission


def _mission(n=12, cable=2.5):
    return parse_mission({"name": "t", "payload": {"mass_kg": 3.0}, "robots": {"count": n, "ring_radius_m": 2.0,
                          "defaults": {"cable_length_m": cable}}})


def test_design_is_shared_by_equal_inputs_and_recomputed_for_an_edited_mission():
    m = _mission()
    a, b = build_plan(m, 1).design, build_plan(m, 7).design
    assert a is b                                        # 12 plans, one design
    fresh = _compute_design(m, 1.0, 2.0)
    memo = formation_design(m, 1.0, 2.0)
    assert memo.l_ij0_m == fresh.l_ij0_m and np.array_equal(memo.l_i0_m, fresh.l_i0_m)
    assert formation_design(m, 1.5, 2.0).l_ij0_m != memo.l_ij0_m    # the gains are in the key
    m.robots.defaults.cable_length_m = 3.0               # an edited mission gets its own design
    edited = build_plan(m, 1).design
    assert edited is not a and np.all(edited.cable_length_m == 3.0) and np.all(a.cable_length_m == 2.5)


def test_spacing_is_the_nearest_designed_neighbour_distance():
    d = build_plan(_mission(n=12), 1).design
    # 12 robots on a 2 m ring: chord 2 * 2 * sin(pi / 12)
    assert abs(d.spacing_m - 4.0 * np.sin(np.pi / 12)) < 1e-9
