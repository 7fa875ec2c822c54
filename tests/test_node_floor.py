"""`controller.gains.node_drop_floor_m` (addition `low_hook_node`): a cable hook that has sunk to
within the floor of the payload hook (the nodes use the payload reference's altitude) keeps its
virtual node on the node layer; without it the node is put below the robot and the node-robot
spring dives the robot into the ground (faults seeds 6, 7: -100 ... -1600 N, docs/CONTROL.md
"The dive below the payload reference"). Numbers on one robot of the faults ring."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control import kernels as K
from flightstack.control.dissipative import DissipativeController
from flightstack.control.types import Observation, ReferenceSample
from flightstack.plan import build_plan
from tests.pointmass import make_mission

FAULTS_GAINS = {"tau_hor_s": 2.0, "k_sep": 30.0, "c_sep": 20.0, "sep_fraction": 0.95, "follow_speed_m_s": 0.5}


def _robot1(gains: dict) -> DissipativeController:
    m = make_mission(n=5, mass_kg=5.0, cable_m=2.02, ring_m=1.2, controller={"gains": gains})
    return DissipativeController(m, 1, build_plan(m, 1).design)


def _sunk(c: DissipativeController, hook_above_payload_hook_m: float, vz_m_s: float = -2.0):
    """Robot 1 on its design bearing and radius, its hook this far above the payload reference's
    hook (negative: below), sinking at vz_m_s, the payload reference hanging at 4 m, perceived on it."""
    d, hh = c.design, c.design.half_height_m
    az, r = float(d.azimuth_rad[0]), float(d.radius_m[0])
    pay_ref = np.array([0.0, 0.0, 4.0])
    hook = pay_ref + [r * math.cos(az), r * math.sin(az), hh + hook_above_payload_hook_m]
    ref = ReferenceSample(12.0, pay_ref + [0.0, 0.0, d.node_offset_m], np.zeros(3), np.zeros(3), pay_ref.copy())
    obs = Observation(12.0, hook + [0.0, 0.0, d.hook_below_m], np.array([0.0, 0.0, vz_m_s]), [], pay_ref.copy(),
                      np.zeros(3), np.array([0.0, 0.0, -5.0]), True)
    c.reset()
    return c.compute(obs, ref).terms, ref


def test_a_hook_below_the_payload_reference_is_dived_without_the_floor_and_lifted_with_it():
    for below in (0.1, 0.0, -0.3, -1.0):
        old, ref = _sunk(_robot1(FAULTS_GAINS), below)
        new, _ = _sunk(_robot1({**FAULTS_GAINS, "node_drop_floor_m": 0.3}), below)
        h_c = float(ref.q0_m[2])
        assert old["virtual_node_m"][2] < h_c - 2.0               # without: the line extended below the layer
        assert new["virtual_node_m"][2] == h_c                    # with: on the node layer
        assert new["spring_robot"][2] + new["damping_robot"][2] > 70.0     # and the spring lifts the robot
        assert new["acceleration_m_s2"][2] > 15.0                 # at the thrust ceiling (0.9 x 88 N / m_eff - g)
        if below < 0.0:                                           # hook below the payload hook: the dive
            assert old["spring_robot"][2] + old["damping_robot"][2] < -90.0
            assert old["acceleration_m_s2"][2] == pytest.approx(-0.75 * 9.81)   # the thrust floor (0.25 g)
    old_low, _ = _sunk(_robot1(FAULTS_GAINS), -1.0)
    old_mid, _ = _sunk(_robot1(FAULTS_GAINS), -0.3)
    assert old_low["spring_robot"][2] < 4 * old_mid["spring_robot"][2]   # the runaway: the lower, the harder down


def test_the_floor_leaves_a_hook_above_it_alone_and_the_node_layer_velocity():
    for above in (0.31, 1.0, 1.6):
        old, _ = _sunk(_robot1(FAULTS_GAINS), above)
        new, _ = _sunk(_robot1({**FAULTS_GAINS, "node_drop_floor_m": 0.3}), above)
        for k in ("acceleration_m_s2", "virtual_node_m", "spring_robot", "damping_robot"):
            np.testing.assert_array_equal(new[k], old[k])
    # on the floor: q on the node layer exactly, moving with it (dq_z = dh_c): virtual_node by hand
    p, v = np.array([1.2, 0.0, 4.0]), np.array([0.3, 0.1, -2.0])
    pay, pay_v = np.array([0.0, 0.0, 4.1]), np.array([0.5, 0.0, 0.2])
    q, dq = np.empty(3), np.empty(3)
    k_d = K.virtual_node(p, v, pay, pay_v, 7.3, 0.2, q, dq, 0.5)
    s, ds = (7.3 - 4.0) / 0.5, (0.2 + 2.0) / 0.5
    np.testing.assert_allclose(q, [1.2 + s * 1.2, 0.0, 7.3], rtol=1e-12)
    np.testing.assert_allclose(dq, [0.3 + ds * 1.2 + s * (0.3 - 0.5), 0.1 + s * 0.1, 0.2], rtol=1e-12)
    assert k_d == pytest.approx(0.5 / (7.3 - 4.1), rel=1e-12)


def test_a_floor_below_min_drop_keeps_the_papers_denominator_floor():
    """node_drop_floor_m in (0, MIN_DROP_M) (the schema allows it): a hook between the floor and
    MIN_DROP_M over the payload hook must not get a node further out, nor a smaller k_d, than the
    paper's formula gives it (its denominator is floored at MIN_DROP_M): the floor only lifts the
    node onto the layer."""
    p, v = np.array([1.2, 0.0, 4.15]), np.array([0.0, 0.0, 0.0])
    pay, pay_v = np.array([0.0, 0.0, 4.0]), np.zeros(3)        # hook 0.15 m over the payload hook
    q0, dq0, q1, dq1 = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    k0 = K.virtual_node(p, v, pay, pay_v, 7.3, 0.0, q0, dq0, 0.0)
    k1 = K.virtual_node(p, v, pay, pay_v, 7.3, 0.0, q1, dq1, 0.1)
    assert K.MIN_DROP_M > 0.15
    np.testing.assert_allclose(q1[:2], q0[:2], rtol=1e-12)     # the paper's horizontal: 1.2 + (7.3 - 4.15) / 0.3 x 1.2
    assert q1[2] == pytest.approx(7.3, abs=1e-12)               # on the layer
    assert k1 == pytest.approx(k0, rel=1e-12)                   # k_d = MIN_DROP_M / 3.3, not 0.15 / 3.3
