"""`controller.fall_release_thrust_share` (docs/CONTROL.md "Healthy robots that let go"): a robot
sinking fast keeps its cable while it is upright and its own thrust, from its IMU and load cell,
still carries its weight; a failing vehicle (all motors out: free fall; one out: rolled over; or
hanging on its cable below the payload) lets go as quickly as without the share."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.manoeuvres import FALL_DETECT_S, FallReaction

M, G = 2.6, 9.81
TS = np.round(np.arange(0.0, 1.5, 0.02), 6)


def first_release(fr: FallReaction, vz, a_z, f_z, tilt=5.0):
    """Time of the first release with these own samples (constants or functions of t), None: never."""
    val = lambda x, t: x(t) if callable(x) else x
    for t in TS:
        fr.thrust_estimate(t, val(a_z, t), val(f_z, t))
        if fr.triggered(t, val(vz, t), True, tilt_deg=val(tilt, t)):
            return float(t)
    return None


def keep(share=0.7):
    return FallReaction(3.0, thrust_share=share, mass_kg=M, gravity_m_s2=G)


def test_a_healthy_robot_pulled_down_by_its_cable_keeps_it():
    # sinking at 3.5 m/s, still accelerating down at 2 m/s^2, its cable pulling 40 N down: thrust
    # 2.6 x 7.81 + 40 = 60 N, 2.4 x its weight
    assert first_release(keep(), -3.5, -2.0, -40.0) is None
    assert first_release(FallReaction(3.0), -3.5, -2.0, -40.0) == pytest.approx(FALL_DETECT_S)   # without the share


@pytest.mark.parametrize("what, a_z, f_z, tilt", [
    ("all motors out, free fall, cable slack", -9.3, 0.0, 20.0),
    ("all motors out, hanging on its cable below the payload", -4.0, 30.0, 10.0),
    ("one motor out, rolled over, three motors pushing", 5.0, 0.0, 110.0),
])
def test_a_failing_vehicle_lets_go_as_quickly_as_without_the_share(what, a_z, f_z, tilt):
    t_keep = first_release(keep(), -3.5, a_z, f_z, tilt)
    assert t_keep == pytest.approx(first_release(FallReaction(3.0), -3.5, a_z, f_z, tilt)) == pytest.approx(FALL_DETECT_S), what


def test_a_kept_vehicle_lets_go_at_once_when_its_thrust_goes():
    # carried (thrust 60 N) for 0.6 s, then its motors stop: released within the thrust low-pass
    # (FALL_THRUST_TAU_S 0.1 s: 60 N falls below 0.7 x 25.5 N in ~0.13 s), not after a new FALL_DETECT_S
    fr = keep()
    t = first_release(fr, -3.5, lambda t: -2.0 if t < 0.6 else -9.3, lambda t: -40.0 if t < 0.6 else 0.0)
    assert 0.6 < t <= 0.6 + 0.16
    assert first_release(keep(), -3.5, -2.0, -40.0, lambda t: 5.0 if t < 0.6 else 80.0) == pytest.approx(0.6)   # rolled over


def test_the_thrust_estimate_is_newton_on_the_own_body():
    fr = keep()
    assert math.isnan(fr.thrust_estimate(0.0, math.nan, -10.0))          # no IMU sample yet: no estimate
    assert fr.thrust_estimate(0.02, 0.0, -10.0) == pytest.approx(M * G + 10.0)   # hover, 10 N cable share
    for t in np.arange(0.04, 1.0, 0.02):                                 # free fall: decays to 0 N
        est = fr.thrust_estimate(t, -G, 0.0)
    assert abs(est) < 0.01
    assert fr.thrust_estimate(1.0, math.nan, 0.0) == pytest.approx(est)   # a missing sample keeps the estimate
