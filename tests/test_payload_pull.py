"""`controller.gains.k_payload` (addition `payload_pull`): each robot pulls the formation along the
low-passed error of its own perceived payload to the payload reference (kernels.dissipative_step;
docs/CONTROL.md "The payload's horizontal excursions"): numbers on one robot of the faults ring."""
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
DT_S = 0.02


def _robot1(gains: dict, additions: dict | None = None) -> DissipativeController:
    """Robot 1 of the faults campaign's ring (5 robots on 1.2 m, 2.02 m cables, 5 kg)."""
    c = {"gains": gains}
    if additions:
        c["additions"] = additions
    m = make_mission(n=5, mass_kg=5.0, cable_m=2.02, ring_m=1.2, controller=c)
    return DissipativeController(m, 1, build_plan(m, 1).design)


def _fly(c: DissipativeController, offset_m, steps: int, *, seen=lambda k: True, pay_z_m: float = 4.0):
    """`steps` control steps with the payload hanging at pay_z_m, perceived offset_m (x, y) off its
    reference (robot 1 in its slot around the perceived payload, taut cable); the last terms."""
    d, hh = c.design, c.design.half_height_m
    az, r, v = float(d.azimuth_rad[0]), float(d.radius_m[0]), float(d.vertical_m[0])
    pay_ref = np.array([0.0, 0.0, pay_z_m])
    pay = pay_ref + [offset_m[0], offset_m[1], 0.0]
    hook = pay + [r * math.cos(az), r * math.sin(az), hh + v]
    force = 12.0 * (pay + [0, 0, hh] - hook) / np.linalg.norm(pay + [0, 0, hh] - hook)
    t = None
    for k in range(steps):
        ts = 12.0 + DT_S * k
        ref = ReferenceSample(ts, pay_ref + [0.0, 0.0, d.node_offset_m], np.zeros(3), np.zeros(3), pay_ref.copy())
        obs = Observation(ts, hook + [0.0, 0.0, d.hook_below_m], np.zeros(3), [],
                          pay.copy() if seen(k) else None, np.zeros(3), force, True)
        t = c.compute(obs, ref).terms
    return t


def test_payload_pull_is_the_low_passed_error_times_the_gain_by_hand():
    c = _robot1({**FAULTS_GAINS, "k_payload": 10.0})
    t = _fly(c, (0.8, -0.3), 100)
    # the first step has dt 0 (no filter step); 99 steps of a first-order low-pass with tau 1 s
    grown = 1.0 - (1.0 - DT_S / K.PAYLOAD_PULL_TAU_S) ** 99                    # 0.865
    np.testing.assert_allclose(t["payload_pull"], [-8.0 * grown, 3.0 * grown, 0.0], rtol=1e-12)
    assert abs(t["payload_pull"][0]) == pytest.approx(6.917, abs=1e-3)         # towards the reference
    # it is in the setpoint: the same flight with the gain 0 differs by the pull / m_eff
    off = _robot1(FAULTS_GAINS)
    t0 = _fly(off, (0.8, -0.3), 100)
    np.testing.assert_array_equal(t0["payload_pull"], 0.0)
    da = (np.asarray(t["a_unsaturated"]) - np.asarray(t0["a_unsaturated"]))[:2]
    np.testing.assert_allclose(da, np.asarray(t["payload_pull"][:2]) / t["m_eff"], rtol=1e-9)


def test_payload_pull_is_capped_at_half_the_capability():
    c = _robot1({**FAULTS_GAINS, "k_payload": 40.0})
    t = _fly(c, (3.0, 4.0), 400)                                              # 5 m off, 200 N uncapped
    p = np.asarray(t["payload_pull"][:2])
    assert np.linalg.norm(p) == pytest.approx(K.PAYLOAD_PULL_SHARE * c.f_max_n, rel=1e-12)   # 10.1 N
    np.testing.assert_allclose(p / np.linalg.norm(p), [-0.6, -0.8], atol=1e-9)


def test_payload_pull_decays_while_the_payload_is_unseen_and_is_off_at_rest_and_by_switch():
    c = _robot1({**FAULTS_GAINS, "k_payload": 10.0})
    seen_then_lost = _fly(c, (1.0, 0.0), 150, seen=lambda k: k < 100)         # lost for the last 50 steps (1 s)
    full = 10.0 * (1.0 - (1.0 - DT_S) ** 99)
    assert seen_then_lost["payload_pull"][0] == pytest.approx(-full * (1.0 - DT_S) ** 50, rel=1e-12)
    resting = _robot1({**FAULTS_GAINS, "k_payload": 10.0})
    t = _fly(resting, (1.0, 0.0), 100, pay_z_m=resting.design.half_height_m)   # reference payload on the ground
    assert t["beta"] == 0.0
    np.testing.assert_array_equal(t["payload_pull"], 0.0)
    switched = _robot1({**FAULTS_GAINS, "k_payload": 10.0}, additions={"payload_pull": False})
    np.testing.assert_array_equal(_fly(switched, (1.0, 0.0), 100)["payload_pull"], 0.0)
