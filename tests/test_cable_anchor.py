"""cable_anchor_share (kernels.dissipative_step): with the payload beyond the camera's range, the
load-share integral's payload-altitude anchor reads the payload hook's altitude along the own taut
cable (docs/CONTROL.md "The unseen payload's altitude"): numbers on one robot of a 5-robot ring."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control import kernels as K
from flightstack.control.dissipative import DissipativeController
from flightstack.control.types import Observation, ReferenceSample
from flightstack.plan import build_plan
from tests.pointmass import make_mission

DT = 0.02


def _robot1(share: float) -> DissipativeController:
    m = make_mission(n=5, mass_kg=5.0, cable_m=2.02, ring_m=1.2,
                     controller={"gains": {"cable_anchor_share": share} if share else {}})
    return DissipativeController(m, 1, build_plan(m, 1).design)


def _hanging(c: DissipativeController, high_m: float, tension_n: float, seen: bool, t_s: float):
    """Robot 1 on its design slot around the payload hook, which hangs high_m above its reference
    (1 m up: beta 1), the own cable taut along the design line with tension_n; payload seen or not."""
    d, hh = c.design, c.design.half_height_m
    az = float(d.azimuth_rad[0])
    ref_hook = np.array([0.0, 0.0, 1.0])
    pay_hook = ref_hook + [0.0, 0.0, high_m]
    r, v = float(d.radius_m[0]), float(d.vertical_m[0])
    hook = pay_hook + np.array([r * math.cos(az), r * math.sin(az), v])
    force = tension_n * (pay_hook - hook) / np.linalg.norm(pay_hook - hook)
    ref = ReferenceSample(t_s=t_s, q0_m=ref_hook + [0.0, 0.0, d.node_offset_m - hh], q0_vel_m_s=np.zeros(3),
                          q0_acc_m_s2=np.zeros(3), payload_ref_m=ref_hook - [0.0, 0.0, hh])
    obs = Observation(t_s=t_s, position_m=hook + [0.0, 0.0, d.hook_below_m], velocity_m_s=np.zeros(3),
                      payload_position_m=(pay_hook - [0.0, 0.0, hh]) if seen else None,
                      payload_velocity_m_s=np.zeros(3) if seen else None, cable_force_n=force, attached=True)
    return obs, ref


def _integral_step(share: float, high_m: float, tension_n: float, seen: bool) -> float:
    """The load-share integral's change over one control step (DT) from a fresh state."""
    c = _robot1(share)
    c.compute(*_hanging(c, high_m, tension_n, seen, 12.0))
    before = float(c.state[0]["yield_i_m"])
    after = c.compute(*_hanging(c, high_m, tension_n, seen, 12.0 + DT)).terms["yield_i_m"]
    return after - before


@pytest.mark.parametrize("high_m", [0.3, -0.2, 0.9])
def test_an_unseen_payload_high_on_a_taut_cable_sinks_the_robot_by_the_camera_anchors_rate(high_m):
    off = _integral_step(0.0, high_m, 12.0, seen=False)
    on = _integral_step(0.5, high_m, 12.0, seen=False)
    err = min(max(high_m, -0.5), 0.5)                       # the anchor's clip, as for the camera
    assert on - off == pytest.approx(err * DT / K.YIELD_Z_TAU_S, rel=1e-6, abs=1e-12)
    # the camera's anchor on a seen payload at the same place: the same step
    cam = _integral_step(0.0, high_m, 12.0, seen=True)
    assert on == pytest.approx(cam, rel=1e-6, abs=1e-12)


def test_no_cable_anchor_on_an_underloaded_cable_or_a_seen_payload_or_when_off():
    c = _robot1(0.5)
    t_nom = c.nominal_tension_n(12.0)
    assert t_nom > 5.0
    low = 0.4 * t_nom                                        # below half the nominal: a slackening cable
    assert _integral_step(0.5, 0.4, low, seen=False) == _integral_step(0.0, 0.4, low, seen=False)
    assert _integral_step(0.5, 0.4, 12.0, seen=True) == _integral_step(0.0, 0.4, 12.0, seen=True)
    assert _integral_step(0.0, 0.4, 12.0, seen=False) != _integral_step(0.5, 0.4, 12.0, seen=False)
