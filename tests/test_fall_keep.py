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


class _SinkingLink:
    """tests/test_agent.py's FakeLink, sinking at 3.5 m/s from `sink_t_s` on with this own IMU
    (kinematic acceleration, ENU; all zero: no HIGHRES_IMU)."""

    @staticmethod
    def make(acc_enu_m_s2, sink_t_s=20.0):
        from tests.test_agent import FakeLink

        class Sinking(FakeLink):
            def poll(self, now_s):
                if now_s >= sink_t_s:
                    self.vel[:] = (0.0, 0.0, -3.5)
                super().poll(now_s)
                if now_s >= sink_t_s:
                    self.telemetry.velocity_m_s = np.array([0.0, 0.0, -3.5])
                    self.telemetry.acceleration_m_s2 = np.asarray(acc_enu_m_s2, float)
        return Sinking(start=(1.4, 0.0, 0.0))


def _agent_sinking(acc_enu_m_s2, share=0.7):
    from flightstack.agent import Agent
    from flightstack.phases import Phase
    from tests.test_agent import _stub, make_mission, run
    m = make_mission(n=4, controller={"transport_start_s": 10.0, "fall_release_thrust_share": share})
    link = _SinkingLink.make(acc_enu_m_s2)
    a = Agent(m, 1, link, perception=_stub(m))
    run(a, link, 0.0, 20.0)
    assert a.phase == Phase.TRANSPORT and not link.gripper_open
    run(a, link, 20.0, 21.5)
    return a, link


def test_the_agent_feeds_its_own_imu_and_load_cell_with_their_signs():
    """Agent-level: sinking at 3.5 m/s, accelerating down at g/2, its cable (the stub's planned
    share, pulling down) on it: T_z = m g / 2 + |F_z| carries more than 0.7 m g only with the load
    cell's force taken as pulling the robot down (the sign the perception gives it): kept. The
    same with the force's sign turned, or no IMU at all (an all-zero vector): released."""
    a, link = _agent_sinking((0.0, 0.0, -0.5 * G))
    fz = float(a._obs.cable_force_n[2])
    m = a._fall.mass_kg
    assert fz < -0.2 * m * G                         # the case separates the two signs
    assert not link.gripper_open and a._fall.kept
    assert any("keeping the cable" in text for _, text in a.status.events)
    assert a._fall.thrust_estimate(21.5, math.nan, math.nan) == pytest.approx(0.5 * m * G - fz, rel=0.05)
    a, link = _agent_sinking((0.0, 0.0, 0.0))        # no HIGHRES_IMU: no estimate, released as without the share
    assert link.gripper_open and not any("keeping the cable" in text for _, text in a.status.events)
    a, link = _agent_sinking((0.0, 0.0, -G))         # free fall with the cable still pulling: released
    assert link.gripper_open


def test_the_thrust_share_needs_the_fall_release_speed():
    """fall_release_thrust_share only changes what the descent does: without
    fall_release_speed_m_s it would be a switch that does nothing."""
    from tests.test_agent import make_mission
    with pytest.raises(ValueError, match="fall_release_thrust_share needs fall_release_speed_m_s"):
        make_mission(n=4, controller={"fall_release_speed_m_s": None, "fall_release_thrust_share": 0.7})
    assert make_mission(n=4, controller={"fall_release_thrust_share": 0.7}).controller.fall_release_thrust_share == 0.7
