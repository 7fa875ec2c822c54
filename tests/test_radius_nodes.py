"""The `radius_nodes` addition (controller.gains.radius_nodes_incl; kernels.radius_node,
DissipativeController._set_radius_geometry; docs/CONTROL.md "A ring that keeps its radius"):
the virtual nodes built at fixed drops, so that the node springs hold each hook's horizontal radius
from the payload and its height follows its own cable. Numbers on the faults ring (5 robots on
1.2 m, 2.02 m nominal cables, 5 kg)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control.dissipative import DissipativeController
from flightstack.control.types import Neighbour
from flightstack.plan import build_plan
from tests.pointmass import Noise, PointMassSwarm, make_mission
from tests.test_handover_ring import FAULTS_GAINS, _hanging as _hanging_hook


NOMINAL_M = 2.02


def _robot1(gains: dict) -> DissipativeController:
    m = make_mission(n=5, mass_kg=5.0, cable_m=NOMINAL_M, ring_m=1.2, controller={"gains": gains})
    return DissipativeController(m, 1, build_plan(m, 1).design)


def _hanging(c: DissipativeController, radius_m: float, rise_m: float, tension_n: float = 12.0):
    """test_handover_ring's pose (payload hook 1 m up, hanging), with the node layer at the
    design's node offset above the payload *centre* (as the reference puts it)."""
    obs, ref = _hanging_hook(c, radius_m, rise_m, tension_n)
    ref.q0_m[2] -= c.design.half_height_m
    return obs, ref


def _lift_for(c: DissipativeController, cable_m: float) -> float:
    """What own_cable_slot hands the loop for a cable of cable_m: its drop on the design radius
    minus the design drop."""
    r, v = float(c.design.radius_m[0]), float(c.design.vertical_m[0])
    return math.sqrt(cable_m ** 2 - r ** 2) - v


def test_radius_nodes_off_by_default_and_at_the_nominal_cable_the_cone_node():
    off = _robot1(FAULTS_GAINS)
    on = _robot1({**FAULTS_GAINS, "radius_nodes_incl": 0.8})
    r_d = float(on.design.radius_m[0])
    a = off.compute(*_hanging(off, r_d, 0.0)).terms
    b = on.compute(*_hanging(on, r_d, 0.0)).terms
    # on the design pose both constructions give the same node and rest length (to rounding)
    np.testing.assert_allclose(b["virtual_node_m"], a["virtual_node_m"], atol=1e-12)
    assert float(on.params["l_i0_m"]) == pytest.approx(float(off.params["l_i0_m"]), abs=1e-12)   # rest length before the yield
    assert b["k_d"] == pytest.approx(a["k_d"], abs=1e-12)
    # off the design height the paper's node swings out along the cable line, the fixed-drop one does not
    a = off.compute(*_hanging(off, r_d, -0.6)).terms
    b = on.compute(*_hanging(on, r_d, -0.6)).terms
    ring = float(on.design.node_centre_rest_m[0])
    assert math.hypot(*b["virtual_node_m"][:2]) == pytest.approx(ring, abs=1e-9)            # 2.38 m
    assert math.hypot(*a["virtual_node_m"][:2]) > ring + 1.0                                  # 3.7 m


def test_a_short_cable_rests_at_its_radius_on_the_radius_nodes_and_is_pulled_in_on_the_cone():
    """A 0.7 x cable (1.41 m) measured by own_cable_slot: with radius_nodes the hook's pose at
    r = min(1.2, 0.8 x 1.41) = 1.13 m, taut, is at rest (node on the design ring, node-robot spring
    unstretched); on the paper's cone the same pose has its node 4.3 m out and the centre edge
    pulls it in by ~8 N."""
    short = 0.7 * NOMINAL_M
    on = _robot1({**FAULTS_GAINS, "radius_nodes_incl": 0.8})
    off = _robot1(FAULTS_GAINS)
    for c in (on, off):
        c.set_cable_lift(_lift_for(c, short))
    r = min(1.2, 0.8 * short)
    rise = math.sqrt(short ** 2 - r ** 2) - float(on.design.vertical_m[0])        # the hook's height vs the design drop
    az = float(on.design.azimuth_rad[0])
    u = np.array([math.cos(az), math.sin(az), 0.0])
    t_nom = on.nominal_tension_n(12.0)                                             # no admittance yield
    b = on.compute(*_hanging(on, r, rise, t_nom)).terms
    assert b["yield_m"] == 0.0
    assert math.hypot(*b["virtual_node_m"][:2]) == pytest.approx(float(on.design.node_centre_rest_m[0]), abs=1e-9)
    assert b["l_i"] == pytest.approx(b["l_i0"], abs=1e-9)
    np.testing.assert_allclose(b["spring_robot"], 0.0, atol=1e-8)
    assert abs(b["spring_nodes"] @ u) < 1e-8                                       # alone with the centre edge: at rest
    a = off.compute(*_hanging(off, r, rise, t_nom)).terms
    assert math.hypot(*a["virtual_node_m"][:2]) > 4.0
    assert a["spring_nodes"] @ u < -5.0                                            # pulled in


def test_a_neighbours_height_does_not_move_its_node_on_the_radius_nodes():
    """Neighbour 2 at its design radius, 0.5 m lower (a shorter cable): its node as robot 1
    computes it stays put with radius_nodes (the node-spring force on robot 1 unchanged to 1e-9);
    on the paper's cone its node moves out along its cable line and robot 1 feels > 1 N more."""
    forces = {}
    for name, gains in (("on", {**FAULTS_GAINS, "radius_nodes_incl": 0.8}), ("off", FAULTS_GAINS)):
        c = _robot1(gains)
        d = c.design
        az2 = float(d.azimuth_rad[1])
        r2 = float(d.radius_m[1])
        out = []
        for dz in (0.0, -0.5):
            obs, ref = _hanging(c, float(d.radius_m[0]), 0.0)
            nb = np.array([r2 * math.cos(az2), r2 * math.sin(az2),
                           1.0 + float(d.vertical_m[1]) + dz + d.hook_below_m])
            obs.neighbours = [Neighbour(2, nb, np.zeros(3))]
            c.reset()
            out.append(np.array(c.compute(obs, ref).terms["spring_nodes"][:2]))
        forces[name] = float(np.linalg.norm(out[1] - out[0]))
    assert forces["on"] < 1e-9
    assert forces["off"] > 1.0


def _ring_radii(gains: dict, scales: tuple, seconds: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Point-mass faults ring, 5 robots told the nominal 2.02 m cable but flying cables x scales,
    each told its own length as own_cable_slot measures it (set_cable_lift); started on the
    design azimuths at 0.594 x their cable out (the paper's equilibrium), just slack; the payload
    lifted to 5 m and held. Returns the hooks' horizontal radius from the payload and their height
    above the payload hook, each robot's median over the last 8 s."""
    robots = [{"truth": {"cable_length_m": NOMINAL_M * s}} for s in scales]
    m = make_mission(n=5, mass_kg=5.0, cable_m=NOMINAL_M, ring_m=1.2, controller={"gains": gains},
                     robots_list=robots)
    sim = PointMassSwarm(m, seed=3, noise=Noise(gnss_m=0.0, neighbour_m=0.0, payload_m=0.0, tension_n=0.0))
    d = sim.design
    incl = 1.2 / NOMINAL_M
    for i, c in enumerate(sim.ctrl):
        length = NOMINAL_M * scales[i]
        r, v = float(c.design.radius_m[i]), float(c.design.vertical_m[i])
        c.set_cable_lift(math.sqrt(length ** 2 - r ** 2) - v)
        rr, vv = incl * length, math.sqrt(1 - incl ** 2) * length
        sim.X[i] = sim.P + [rr * math.cos(d.azimuth_rad[i]), rr * math.sin(d.azimuth_rad[i]), sim.hh + vv + sim.hb - 0.05]
    rec = sim.run(seconds)
    t = rec["t_s"]
    k = t > seconds - 8.0
    hooks = rec["robots_m"][k] - [0.0, 0.0, sim.hb]
    pay_hook = rec["payload_m"][k][:, None, :] + [0.0, 0.0, sim.hh]
    rad = np.linalg.norm(hooks[:, :, :2] - pay_hook[:, :, :2], axis=2)
    hgt = hooks[:, :, 2] - pay_hook[:, :, 2]
    return np.median(rad, axis=0), np.median(hgt, axis=0)


@pytest.mark.slow
def test_point_mass_ring_keeps_its_radius_with_cables_it_is_not_told():
    scales = (0.7, 1.3, 0.8, 1.2, 1.0)
    want = np.minimum(1.2, 0.8 * NOMINAL_M * np.array(scales))          # 1.13, 1.2, 1.2, 1.2, 1.2
    on_r, on_h = _ring_radii({**FAULTS_GAINS, "radius_nodes_incl": 0.8}, scales)
    off_r, off_h = _ring_radii(FAULTS_GAINS, scales)
    # the paper's cone: each radius scales with its cable (0.7 x: ~0.85 m)
    assert off_r[0] < 0.95 and off_r[1] > 1.45
    # radius_nodes: every hook within 0.1 m of its target radius, the short cable's ring no smaller than 1.05 m
    np.testing.assert_allclose(on_r, want, atol=0.1)
    # and the height follows the cable: the 1.3 x robot flies > 1 m above the 0.7 x one
    assert on_h[1] - on_h[0] > 1.0


def test_warm_start_with_radius_nodes_starts_the_node_robot_spring_at_rest():
    """warm_handover with radius_nodes: the load-share integral is set from the gap between the
    robot's distance to its node and the rest length, in metres of yield; with radius_nodes a metre
    of yield lengthens the rest length by yield_len_ratio (not yield_ratio), so the spring starts at
    rest only if the gap is divided by that ratio (test_handover_ring checks the same without it)."""
    c = _robot1({**FAULTS_GAINS, "radius_nodes_incl": 0.8})
    assert float(c.params["yield_len_ratio"]) != pytest.approx(float(c.params["yield_ratio"]), rel=0.1)
    obs, ref = _hanging(c, float(c.design.radius_m[0]), rise_m=0.3)    # hook 0.3 m above its design drop
    c.reset()
    cold = c.compute(obs, ref).terms
    assert abs(cold["l_i"] - cold["l_i0"]) > 0.1                        # cold: the spring is stretched
    c.warm_start(obs, ref, np.zeros(2))
    warm = c.compute(obs, ref).terms
    assert warm["l_i0"] == pytest.approx(warm["l_i"], abs=1e-9)         # warm: at rest
    np.testing.assert_allclose(warm["spring_robot"], 0.0, atol=1e-9)
