"""The law's vertical loop that rings on the faults preset (docs/CONTROL.md "The vertical loop
that rings"): `controller.gains.node_rate_drop_share` (the nodes' horizontal rate taken with the
drop floored at a share of the design drop) and `controller.gains.yield_climb_m_s` (the tension
admittance's climb rate bounded). Numbers on one robot of the faults preset's field ring (3.5 m
cables on a 2.0 m ring, 5 kg)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control import kernels as K
from flightstack.control.dissipative import DissipativeController
from flightstack.control.types import Observation, ReferenceSample
from flightstack.plan import build_plan
from tests.pointmass import make_mission

FAULTS_GAINS = {"tau_hor_s": 2.0, "k_sep": 30.0, "c_sep": 20.0, "sep_fraction": 0.95, "follow_speed_m_s": 0.5,
                "node_drop_floor_m": 0.3}


def _robot1(gains: dict) -> DissipativeController:
    m = make_mission(n=5, mass_kg=5.0, cable_m=3.5, ring_m=2.0, controller={"gains": gains})
    return DissipativeController(m, 1, build_plan(m, 1).design)


def _climbing(c: DissipativeController, below_design_m: float, vz_m_s: float):
    """Robot 1 on its design bearing and radius, its hook below_design_m under its design drop,
    climbing at vz_m_s; the payload reference hanging at 4 m, perceived on it, 12 N of cable."""
    d, hh = c.design, c.design.half_height_m
    az, r, v = float(d.azimuth_rad[0]), float(d.radius_m[0]), float(d.vertical_m[0])
    pay_ref = np.array([0.0, 0.0, 4.0])
    hook = pay_ref + [r * math.cos(az), r * math.sin(az), hh + v - below_design_m]
    ref = ReferenceSample(12.0, pay_ref + [0.0, 0.0, d.node_offset_m], np.zeros(3), np.zeros(3), pay_ref.copy())
    u = (pay_ref + [0.0, 0.0, hh]) - hook
    obs = Observation(12.0, hook + [0.0, 0.0, d.hook_below_m], np.array([0.0, 0.0, vz_m_s]), [], pay_ref.copy(),
                      np.zeros(3), 12.0 * u / np.linalg.norm(u), True)
    c.reset()
    return c.compute(obs, ref).terms


def test_the_node_rate_floor_takes_the_dz2_gain_out_of_the_own_climb():
    """A hook 1.2 / 1.8 m below its design drop (2.87 m) climbing at 2 m/s: the paper's node runs
    sideways at rel (h_c - h_p) / dz^2 x 2 m/s and the node-robot damper c_i answers with 1.7-2.9x
    its design-drop force (-23.6 N vertical); with the floor at the design drop the damper is back at
    or below the design drop's, and q_i, k_d and the node-robot spring are unchanged."""
    at_design = _climbing(_robot1(FAULTS_GAINS), 0.0, 2.0)
    for below, paper_z in ((1.2, -35.0), (1.8, -60.0)):
        old = _climbing(_robot1(FAULTS_GAINS), below, 2.0)
        new = _climbing(_robot1({**FAULTS_GAINS, "node_rate_drop_share": 1.0}), below, 2.0)
        np.testing.assert_array_equal(new["virtual_node_m"], old["virtual_node_m"])
        np.testing.assert_array_equal(new["spring_robot"], old["spring_robot"])
        assert new["k_d"] == old["k_d"]
        assert old["damping_robot"][2] < paper_z                                  # the paper's node rate
        assert abs(new["damping_robot"][2]) < 1.0 * abs(at_design["damping_robot"][2])
        assert abs(new["damping_robot"][0]) < 0.6 * abs(old["damping_robot"][0])  # and sideways
        assert abs(new["damping_nodes"][0]) < 0.6 * abs(old["damping_nodes"][0])  # the node dampers too
    # by hand, virtual_node: the horizontal rate with the drop floored at D, the vertical the layer's
    p, v = np.array([2.0, 0.0, 5.5]), np.array([0.0, 0.0, 2.0])
    pay, pay_v = np.array([0.0, 0.0, 4.125]), np.zeros(3)
    h_c, D = 8.6, 2.87
    q0, dq0, q1, dq1 = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    k0 = K.virtual_node(p, v, pay, pay_v, h_c, 0.0, q0, dq0, 0.3, 0.0)
    k1 = K.virtual_node(p, v, pay, pay_v, h_c, 0.0, q1, dq1, 0.3, D)
    dz, up = 5.5 - 4.125, h_c - 5.5
    assert dq0[0] == pytest.approx(-2.0 * (h_c - 4.125) / dz ** 2 * 2.0, rel=1e-12)   # -9.5 m/s
    assert dq1[0] == pytest.approx(-2.0 * (D + up) / D ** 2 * 2.0, rel=1e-12)         # -3.0 m/s
    assert dq1[2] == pytest.approx(0.0, abs=1e-12) and dq0[2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(q1, q0)
    assert k1 == k0


def test_the_node_rate_floor_leaves_a_hook_above_it_alone():
    for below in (0.0, -0.5):          # at and above the design drop: bit for bit the paper's node rate
        old = _climbing(_robot1(FAULTS_GAINS), below, 2.0)
        new = _climbing(_robot1({**FAULTS_GAINS, "node_rate_drop_share": 1.0}), below, 2.0)
        for k in ("acceleration_m_s2", "damping_robot", "damping_nodes", "friction"):
            np.testing.assert_array_equal(new[k], old[k])


def _slackening(gains: dict, tension_n) -> np.ndarray:
    """Robot 1 hovering on its design point while its load cell reads tension_n[k] at step k (50 Hz):
    the admittance's yield (m, + = sink) per step."""
    c = _robot1(gains)
    d, hh = c.design, c.design.half_height_m
    az, r, v = float(d.azimuth_rad[0]), float(d.radius_m[0]), float(d.vertical_m[0])
    pay_ref = np.array([0.0, 0.0, 4.0])
    hook = pay_ref + [r * math.cos(az), r * math.sin(az), hh + v]
    u = (pay_ref + [0.0, 0.0, hh]) - hook
    u /= np.linalg.norm(u)
    c.reset()
    out = []
    for k, t_n in enumerate(tension_n):
        t = 12.0 + 0.02 * k
        ref = ReferenceSample(t, pay_ref + [0.0, 0.0, d.node_offset_m], np.zeros(3), np.zeros(3), pay_ref.copy())
        obs = Observation(t, hook + [0.0, 0.0, d.hook_below_m], np.zeros(3), [], pay_ref.copy(), np.zeros(3),
                          t_n * u, True)
        out.append(c.compute(obs, ref).terms["yield_m"])
    return np.array(out)


def test_the_yield_climb_bound_slows_the_climb_on_a_slack_cable_and_not_the_sink():
    """A cable at 25 N (over the ~14 N planned share) goes slack (0 N) at 1 s: without the bound the
    admittance asks for > 1 m of climb (yield from +0.7 to < -0.5 m) within 1 s, with 0.3 m/s at most
    0.3 m in that second; a cable that snatches (0 -> 25 N) sinks the robot as fast as without."""
    slack = [25.0] * 50 + [0.0] * 50
    old, new = _slackening(FAULTS_GAINS, slack), _slackening({**FAULTS_GAINS, "yield_climb_m_s": 0.3}, slack)
    np.testing.assert_array_equal(new[:50], old[:50])          # steady pull: nothing to bound
    assert old[49] > 0.6 and old[-1] < -0.4                     # the paper-side admittance: > 1 m in 1 s
    assert old[49] - old[-1] > 1.0
    assert new[49] - new[-1] <= 0.3 * 1.0 + 1e-9                # bounded: 0.3 m in the second
    assert np.all(np.diff(new[50:]) >= -0.3 * 0.02 - 1e-12)
    snatch = [0.0] * 50 + [25.0] * 50
    old_s = _slackening(FAULTS_GAINS, snatch)
    new_s = _slackening({**FAULTS_GAINS, "yield_climb_m_s": 0.3}, snatch)
    assert old_s[-1] - old_s[55] > 0.5                          # the sink under the snatch ...
    # ... is the same with the bound once the bounded climb before it has been made up
    assert new_s[-1] == pytest.approx(old_s[-1], abs=1e-9)


def test_both_gains_off_by_default():
    c = _robot1(FAULTS_GAINS)
    assert float(c.gains["node_rate_drop_share"]) == 0.0 and float(c.gains["yield_climb_m_s"]) == 0.0
    assert float(c.params["rate_drop_m"]) == 0.0 and float(c.params["nb_rate_drop_m"]) == 0.0
    on = _robot1({**FAULTS_GAINS, "node_rate_drop_share": 0.8})
    assert float(on.params["rate_drop_m"]) == pytest.approx(0.8 * float(on.design.vertical_m[0]), rel=1e-12)
