"""`controller.gains.node_rest_map` (the `mapped_rest_lengths` addition): on a disc whose outer
cables lean, one node-layer rest length for every node-node edge leaves the designed layout far
from an equilibrium of the node springs; the mapped rest lengths and the corrected centre rest
lengths make it one (docs/CONTROL.md "A disc's node springs")."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flightstack.control import kernels as K
from flightstack.control.design import mapped_rest_design
from flightstack.control.dissipative import DissipativeController
from flightstack.control.types import Neighbour, Observation, ReferenceSample
from flightstack.plan import build_plan
from mission.loader import load_mission, parse_mission

ROOT = Path(__file__).resolve().parents[1]
ANALOGUE = ROOT / "docs" / "results" / "swarm500_analogue" / "a100_base.yaml"


def _disc(node_rest_map: float, fade: float = 0.0):
    d = load_mission(ANALOGUE).model_dump(by_alias=True, exclude_none=True)
    d["controller"].setdefault("gains", {}).update(node_rest_map=node_rest_map, node_edge_fade=fade)
    return parse_mission(d)


def _node_forces_at_design(m, robots):
    """Radial node-spring force (N, outward +) on each robot in `robots` with every robot at its
    designed hook, hanging, the payload perceived at its reference and every neighbour tracked."""
    design = build_plan(m, 1).design
    hh, hb = design.half_height_m, design.hook_below_m
    p_ref = np.array([0.0, 0.0, hh + 5.0])
    xyz = np.stack([design.radius_m * np.cos(design.azimuth_rad), design.radius_m * np.sin(design.azimuth_rad),
                    p_ref[2] + hh + design.vertical_m + hb], axis=1)
    ref = ReferenceSample(1.0, p_ref + [0.0, 0.0, design.node_offset_m], np.zeros(3), np.zeros(3), p_ref.copy())
    out = []
    for k in robots:
        c = DissipativeController(m, k, build_plan(m, k).design)
        nb = [Neighbour(j, xyz[j - 1], np.zeros(3)) for j in range(1, m.robot_count + 1) if j != k]
        o = Observation(1.0, xyz[k - 1], np.zeros(3), nb, p_ref.copy(), np.zeros(3), np.array([0.0, 0.0, -9.0]), True)
        sn = np.asarray(c.compute(o, ref).terms["spring_nodes"])[:2]
        u = xyz[k - 1, :2] / max(np.linalg.norm(xyz[k - 1, :2]), 1e-9)
        out.append(float(sn @ u))
    return np.array(out)


def test_the_designed_disc_is_an_equilibrium_of_the_mapped_node_springs():
    robots = list(range(2, 101, 14))
    off = _node_forces_at_design(_disc(0.0), robots)
    on = _node_forces_at_design(_disc(1.0), robots)
    faded = _node_forces_at_design(_disc(1.0, 1.0), robots)
    # one rest length (4.97 m on 2.2-3.7 m hook edges): the middle rings pushed out by ~15 N
    assert np.max(off) > 10.0
    # mapped (and faded): the radial residual is absorbed by the centre rest lengths
    assert np.max(np.abs(on)) < 0.05 * np.max(np.abs(off))
    assert np.max(np.abs(faded)) < 0.05 * np.max(np.abs(off))
    # ... which differ with the fade (the faded edges leave another residual)
    c_on, c_fade = mapped_rest_design(_disc(1.0), 10.0, 10.0, 4.0)[3], mapped_rest_design(_disc(1.0), 10.0, 10.0, 4.0, True)[3]
    assert np.max(np.abs(c_on - c_fade)) > 0.1


def test_mapped_rest_length_is_the_mapped_hook_spacing():
    m = _disc(1.0)
    rest, cable, rise, centre = mapped_rest_design(m, 10.0, 10.0, 4.0)
    assert 2.2 < rest < 3.7                       # between the hooks' nearest and farthest design edges
    # a pair on the axis' both sides, rest apart: the node layer scales it by rise / drop
    p_i = np.array([rest / 2, 0.0, 10.0])
    hook = np.array([[-rest / 2, 0.0, 10.0], [8.0 + rest, 0.0, 9.0]])
    out = np.empty(2)
    K.mapped_rest_lengths(p_i, hook, np.zeros(3), np.ones(2), rest, cable, rise, out)
    drop = math.sqrt(cable ** 2 - (rest / 2) ** 2)
    assert math.isclose(out[0], rest * rise / drop, rel_tol=1e-12)
    # the second pair is farther out (rest apart about its midpoint): longer in the node layer
    mid = (p_i[0] + hook[1, 0]) / 2
    a, b = mid + rest / 2, mid - rest / 2
    expect = a * rise / math.sqrt(cable ** 2 - a * a) - b * rise / math.sqrt(cable ** 2 - b * b)
    assert math.isclose(out[1], expect, rel_tol=1e-12) and out[1] > out[0]
    # the centre rest lengths differ from the design node radii by the residual over k_track:
    # up to 2.4 m on the outer ring (all its edges point inwards)
    shift = np.abs(centre - build_plan(m, 1).design.node_centre_rest_m)
    assert 0.5 < np.max(shift) < 3.0


def test_edge_fade():
    assert K.edge_fade(2.0, 3.0, 4.0) == 1.0 and K.edge_fade(3.0, 3.0, 4.0) == 1.0
    assert math.isclose(K.edge_fade(3.5, 3.0, 4.0), 0.5) and K.edge_fade(4.0, 3.0, 4.0) == 0.0
