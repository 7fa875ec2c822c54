"""Landing points of released robots keep a margin from the mission's platform edges."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.landing import Footprint, LandingSurfaces
from flightstack.manoeuvres import (
    CLEAR_ARRIVED_M,
    LAND_DRIFT_M,
    FlyClear,
    clear_landing_surfaces,
)
from flightstack.plan import build_plan
from mission import MISSION_DIR
from mission.loader import load_mission, parse_mission, read_yaml

TERRACE = Footprint(32.0, 40.0, -4.0, 4.0, 5.0)     # five_robots_terrace: centre (36, 0), 8 x 8 m, 5 m high
M = 1.0


@pytest.fixture(scope="module")
def surfaces():
    return LandingSurfaces((TERRACE,), M)


def test_the_margin_is_half_width_plus_gnss_plus_arrival_plus_land_drift():
    plan = build_plan(load_mission(MISSION_DIR / "five_robots_terrace.yaml"), 1)
    s = clear_landing_surfaces(plan)
    assert s.footprints == (TERRACE,)
    assert s.margin_m == pytest.approx(0.52 + 3 * 0.02 + 0.5 + 0.5, abs=1e-12)
    assert CLEAR_ARRIVED_M + LAND_DRIFT_M == 1.0


def test_a_point_well_inside_or_well_outside_is_unchanged(surfaces):
    for xy in ([36.0, 0.0], [34.0, 2.9], [30.9, 0.0], [36.0, -5.0], [0.0, 0.0]):
        out = surfaces.landing_point(xy)
        np.testing.assert_array_equal(out, xy)


def test_a_point_just_outside_an_edge_moves_out_beyond_the_margin(surfaces):
    # the PX4 run's robot 1: 0.16 m beyond the terrace's south edge (y = -4)
    out = surfaces.landing_point([35.06, -4.16])
    np.testing.assert_allclose(out, [35.06, -5.0], atol=1e-12)
    assert surfaces.clearance_m(out) >= M - 1e-9


def test_a_point_just_inside_an_edge_moves_inside_by_the_margin(surfaces):
    out = surfaces.landing_point([35.06, -3.7])            # 0.3 m inside: in by 0.7 m, not out by 1.3
    np.testing.assert_allclose(out, [35.06, -3.0], atol=1e-12)
    out = surfaces.landing_point([39.6, 3.7])               # inside a corner: in on both axes (0.92 m)
    np.testing.assert_allclose(out, [39.0, 3.0], atol=1e-12)
    out = surfaces.landing_point([39.8, 3.9])               # nearer the corner: out past y = 4 (1.1 m, in: 1.2)
    np.testing.assert_allclose(out, [39.8, 5.0], atol=1e-12)


def test_a_point_beside_a_corner_moves_out_along_the_corner_ray(surfaces):
    out = surfaces.landing_point([40.3, 4.4])               # 0.5 m from the (40, 4) corner
    np.testing.assert_allclose(out, [40.0 + 0.6, 4.0 + 0.8], atol=1e-12)
    assert surfaces.clearance_m(out) == pytest.approx(M, abs=1e-12)


def test_a_platform_narrower_than_two_margins_is_never_landed_on():
    s = LandingSurfaces((Footprint(0.0, 1.5, 0.0, 10.0),), M)
    out = s.landing_point([0.75, 5.0])                     # middle of a 1.5 m wide strip
    np.testing.assert_allclose(out, [-1.0, 5.0], atol=1e-12)


def test_two_platforms_side_by_side_the_point_goes_where_both_are_clear():
    s = LandingSurfaces((Footprint(0.0, 4.0, 0.0, 4.0), Footprint(4.5, 8.5, 0.0, 4.0)), M)
    out = s.landing_point([4.25, 2.0])                      # in the 0.5 m gap between them
    assert s.is_safe(out)
    np.testing.assert_allclose(out, [3.0, 2.0], atol=1e-12)   # 1.25 m: onto the first, 1.0 m in


def test_fly_clear_ends_off_the_terrace_edge():
    d = read_yaml(MISSION_DIR / "five_robots_terrace.yaml")
    m = parse_mission(d)
    plan = build_plan(m, 1)
    here = np.array([34.5, -1.3, 6.5])
    c = FlyClear.away_from(plan, here, [34.5, 0.0, 5.2], mid_flight=False, t0_s=0.0)
    # straight out (south) 3 m would be y -4.3 (0.3 m beyond the edge): out to -4 - 1.58
    np.testing.assert_allclose(c.target_m, [34.5, -4.0 - 1.58, 8.5], atol=1e-12)
    d["world"]["platforms"] = []
    d["goals"] = [g if g.get("type") != "lower" else {"type": "lower", "altitude_m": 5.0} for g in d["goals"]]
    c = FlyClear.away_from(build_plan(parse_mission(d), 1), here, [34.5, 0.0, 5.2], mid_flight=False, t0_s=0.0)
    np.testing.assert_allclose(c.target_m, [34.5, -4.3, 8.5], atol=1e-12)   # no platforms: as before
    assert math.isfinite(c.t0_s)


def test_a_bad_half_width_is_refused_in_one_line():
    from mission.loader import MissionError

    d = read_yaml(MISSION_DIR / "five_robots_terrace.yaml")
    d["controller"]["vehicle_half_width_m"] = -1
    with pytest.raises(MissionError, match=r"^controller.vehicle_half_width_m: must be > 0, got -1$"):
        parse_mission(d)


def test_a_path_over_a_platform_clears_its_top():
    """The ramp's end height is CLEAR_CLIMB_M above the highest top under its path (grown by the
    half-width), so a robot below a top it is sent across or onto does not fly into the wall."""
    tall = Footprint(0.0, 4.0, 0.0, 4.0, top_m=6.0)
    s = LandingSurfaces((tall,), M)
    assert s.highest_top_m([-3.0, 2.0], [2.0, 2.0], 0.5) == 6.0          # ends on the top
    assert s.highest_top_m([-3.0, 2.0], [8.0, 2.0], 0.5) == 6.0          # passes over it
    assert s.highest_top_m([-3.0, 4.3], [8.0, 4.3], 0.5) == 6.0          # 0.3 m off its side: inside the pad
    assert s.highest_top_m([-3.0, 4.6], [8.0, 4.6], 0.5) == 0.0          # 0.6 m off: clear
    assert s.highest_top_m([-3.0, -1.0], [-1.0, 6.0], 0.5) == 0.0        # beside it, never over it
    d = read_yaml(MISSION_DIR / "five_robots_terrace.yaml")
    plan = build_plan(parse_mission(d), 1)
    top = next(p.size_m[2] for p in plan.mission.world.platforms)
    low = np.array([30.5, 0.0, top - 1.0])                              # west of the terrace, below its top
    c = FlyClear.away_from(plan, low, [26.0, 0.0, top - 2.0], mid_flight=False, t0_s=0.0)
    assert clear_landing_surfaces(plan).footprints[0].crossed_by(low[:2], c.target_m[:2], 0.52)
    assert c.target_m[2] == pytest.approx(top + 2.0)                     # CLEAR_CLIMB_M above the top
    high = np.array([34.5, -1.3, top + 3.0])                             # above it already: as before
    c = FlyClear.away_from(plan, high, [34.5, 0.0, top + 1.0], mid_flight=False, t0_s=0.0)
    assert c.target_m[2] == pytest.approx(top + 5.0)
