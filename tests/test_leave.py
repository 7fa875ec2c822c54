"""After a robot leaves (motor failure): `controller.gains.node_drop_floor_m` (addition
`low_hook_node`) keeps a low hook's virtual node on the node layer, and
`controller.fall_release_tilt_deg` lets a rolled-over robot let go before it sinks fast
(docs/CONTROL.md "After a robot leaves")."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control import kernels as K
from flightstack.control.dissipative import DissipativeController
from flightstack.control.types import Observation, ReferenceSample
from flightstack.manoeuvres import FALL_DETECT_S, FallReaction, tilt_deg
from flightstack.plan import build_plan
from tests.pointmass import make_mission


def test_virtual_node_of_a_hook_below_the_payload_point():
    """Hook 0.2 m below the payload point, 1.2 m out, layer 3.5 m above the hook: the paper's
    formula (floor only in the denominator) puts the node 2.3 m below the hook and 15 m out; with
    the floor at 0.5 m the node is on the layer, 7 hook offsets out, and its velocity is that of
    the same construction (finite differences)."""
    p, pay, h_c = np.array([1.2, 0.0, 3.9]), np.array([0.0, 0.0, 4.1]), 7.4
    q, dq = np.zeros(3), np.zeros(3)
    K.virtual_node(p, np.zeros(3), pay, np.zeros(3), h_c, 0.0, q, dq)
    assert q[2] == pytest.approx(3.9 + (3.5 / 0.3) * -0.2)             # below the hook
    assert q[0] == pytest.approx(1.2 + (3.5 / 0.3) * 1.2)
    K.virtual_node(p, np.zeros(3), pay, np.zeros(3), h_c, 0.0, q, dq, 0.5)
    assert q[2] == pytest.approx(h_c)
    assert q[0] == pytest.approx(1.2 + (3.5 / 0.5) * 1.2)
    # velocity: the hook moving out and down, the layer rising; compare with a finite difference
    v, dh = np.array([0.3, 0.1, -0.4]), 0.2
    K.virtual_node(p, v, pay, np.zeros(3), h_c, dh, q, dq, 0.5)
    q1, dq1 = np.zeros(3), np.zeros(3)
    eps = 1e-6
    K.virtual_node(p + eps * v, v, pay, np.zeros(3), h_c + eps * dh, dh, q1, dq1, 0.5)
    assert np.allclose((q1 - q) / eps, dq, atol=1e-5)
    # a hook well above the floor: the same node with and without it
    hi = np.array([1.2, 0.0, 5.8])
    a, b = np.zeros(3), np.zeros(3)
    K.virtual_node(hi, v, pay, np.zeros(3), h_c, dh, a, np.zeros(3))
    K.virtual_node(hi, v, pay, np.zeros(3), h_c, dh, b, np.zeros(3), 0.5)
    assert np.array_equal(a, b)


def _robot_below_payload_point(floor_m: float, additions=None) -> np.ndarray:
    ctrl = {"type": "dissipative", "gains": {"node_drop_floor_m": floor_m}}
    if additions is not None:
        ctrl["additions"] = additions
    m = make_mission(n=4, mass_kg=5.0, controller=ctrl)
    c = DissipativeController(m, 1, build_plan(m, 1).design)
    d = c.design
    hh = d.half_height_m
    pay_ref = np.array([0.0, 0.0, 4.0])
    ref = ReferenceSample(10.0, pay_ref + [0, 0, d.node_offset_m], np.zeros(3), np.zeros(3), pay_ref.copy())
    # the payload has sunk 1.5 m under its reference; the robot, dragged with it, hangs 1.4 m out
    # with its hook 0.3 m below the reference's payload hook (the point the nodes use)
    pay = pay_ref - [0.0, 0.0, 1.5]
    x = np.array([1.4, 0.0, pay_ref[2] + hh - 0.3 + d.hook_below_m])
    out = []
    for k in range(5):
        o = Observation(10.0 + 0.02 * k, x, np.zeros(3), [], pay, np.zeros(3), np.array([-6.0, 0.0, -9.0]), True)
        out.append(c.compute(o, ReferenceSample(10.0 + 0.02 * k, ref.q0_m, ref.q0_vel_m_s, ref.q0_acc_m_s2,
                                                ref.payload_ref_m)).terms["spring_robot"].copy())
    return np.array(out)


def test_low_hook_is_lifted_not_pulled_down():
    """The node-robot spring on a robot whose hook is below the payload point: without the floor it
    pulls the robot down (its node is below it: the dive that made healthy survivors let go after a
    motor failure); with node_drop_floor_m 0.5 it pulls the robot up (node on the layer)."""
    old = _robot_below_payload_point(0.0)
    new = _robot_below_payload_point(0.5)
    assert np.all(old[:, 2] < -5.0)
    assert np.all(new[:, 2] > 5.0)


def test_off_is_the_old_law_bit_for_bit():
    """Gain 0, or the addition switched off with a gain set: the paper's node formula exactly."""
    old = _robot_below_payload_point(0.0)
    assert np.array_equal(_robot_below_payload_point(0.5, additions={"low_hook_node": False}), old)
    m = make_mission(n=4, mass_kg=5.0, controller={"type": "dissipative"})
    assert float(DissipativeController(m, 1, build_plan(m, 1).design).gains["node_drop_floor_m"]) == 0.0


def _q(tilt: float) -> np.ndarray:
    """(w, x, y, z) of a roll by `tilt` degrees."""
    h = math.radians(tilt) / 2
    return np.array([math.cos(h), math.sin(h), 0.0, 0.0])


def test_tilt_of_a_quaternion():
    for a in (0.0, 35.0, 60.0, 120.0, 180.0):
        assert tilt_deg(_q(a)) == pytest.approx(a, abs=1e-6)


def test_fall_reaction_on_tilt():
    """Tilted 70 deg while hooked on and not sinking: released after FALL_DETECT_S with the tilt
    threshold 60, never without it, never at 40 deg, and not while unhooked; the speed trigger
    is unchanged."""
    def run(fr, tilt, hooked=True, vz=0.0):
        for k in range(30):
            t = 0.02 * k
            if fr.triggered(t, vz, hooked, tilt_deg=tilt_deg(_q(tilt))):
                return t
        return None
    t = run(FallReaction(3.0, tilt_deg=60.0), 70.0)
    assert t == pytest.approx(FALL_DETECT_S, abs=0.021)
    assert run(FallReaction(3.0), 70.0) is None
    assert run(FallReaction(3.0, tilt_deg=60.0), 40.0) is None
    assert run(FallReaction(3.0, tilt_deg=60.0), 70.0, hooked=False) is None
    assert run(FallReaction(3.0, tilt_deg=60.0), 0.0, vz=-3.5) == pytest.approx(FALL_DETECT_S, abs=0.021)
    assert run(FallReaction(None, tilt_deg=60.0), 70.0) == pytest.approx(FALL_DETECT_S, abs=0.021)
