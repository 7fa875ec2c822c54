"""Delivery centring (`controller.delivery`, flightstack/reference_centring.py): each robot trims its
own reference onto its own perceived payload while the reference is slow. A steady payload offset
is trimmed out in a point-mass swarm; the trim holds through a dropout, a stale link, a fast
reference and other phases; it is clipped; the altitude trim only goes down; off, nothing changes."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control.types import ReferenceSample
from flightstack.phases import Phase
from flightstack.reference_centring import DeliveryCentring
from mission.schema import DeliveryControl
from tests.pointmass import PointMassSwarm, make_mission
from tests.test_agent import FakeLink, StubPerception, run
from flightstack.agent import Agent
from flightstack.plan import build_plan

DT = 0.02


def _ref(t, pay=(12.0, 0.0, 2.0), vel=(0.0, 0.0, 0.0)):
    p = np.array(pay, float)
    return ReferenceSample(t_s=t, q0_m=p + [0.0, 0.0, 5.0], q0_vel_m_s=np.array(vel, float),
                           q0_acc_m_s2=np.zeros(3), payload_ref_m=p)


def _feed(c, t0, t1, offset, kind="lower", vel=(0.0, 0.0, 0.0), carrying=True, seen=True):
    t = t0
    out = None
    while t < t1 - 1e-9:
        ref = _ref(t, vel=vel)
        out = c.update(ref, kind, ref.payload_ref_m + offset if seen else None, carrying)
        t = round(t + DT, 9)
    return out


class _Pushed(PointMassSwarm):
    """The point-mass swarm with a steady horizontal force on the payload from t = 12 s (the
    payload settles off its reference) and, optionally, every robot's own DeliveryCentring."""

    def __init__(self, mission, push_n, centring):
        super().__init__(mission)
        self.push = np.asarray(push_n, float)
        self.cent = [DeliveryCentring(mission.controller.delivery) for _ in range(self.n)] if centring else None

    def _physics(self):
        super()._physics()
        if self.t > 12.0:
            self.PV += self.push / self.M * self.dt

    def _control(self):
        if self.cent is None:
            return super()._control()
        ref = self.ref_sample = self.ref.sample(self.t)
        for i in range(self.n):
            obs = self.observation(i)
            out = self.ctrl[i].compute(obs, self.cent[i].update(ref, self.ref.status.kind, obs.payload_position_m, True))
            self.a_sp[i] = out.acceleration_m_s2
            self.nodes[i] = out.virtual_node_m


def _offsets(centring, centre_integral):
    m = make_mission(n=5, mass_kg=5.0, cable_m=3.5, ring_m=2.0,
                     goals=[{"type": "lift", "altitude_m": 4.0}, {"type": "hold", "duration_s": 400}],
                     controller={"delivery": {"centre_tau_s": 3.0, "centre_max_m": 2.5},
                                 "additions": {"centre_integral": centre_integral}})
    rec = _Pushed(m, (16.0, 0.0, 0.0), centring).run(40.0)
    e = rec["payload_m"][:, :2] - rec["payload_ref_m"][:, :2]
    return rec["t_s"], np.hypot(e[:, 0], e[:, 1])


def test_a_steady_payload_offset_is_trimmed_out_in_a_point_mass_swarm():
    # the law's own centre integral off: the push leaves a steady ~1.5 m offset
    t, off = _offsets(False, False)
    assert off[(t > 20) & (t < 40)].min() > 1.3
    t, on = _offsets(True, False)
    assert on[(t > 12) & (t < 14)].max() > 1.0                 # the push did move it
    assert on[(t > 19) & (t < 21)].min() < 0.3                 # within 8 s of the push
    assert on[(t > 20) & (t < 40)].max() < 0.4                 # a small overshoot (the formation lags q_0) ...
    assert on[(t > 28) & (t < 40)].max() < 0.3                 # ... and it settles
    # with the law's centre integral (on by default) the two integrate side by side
    t, ci = _offsets(False, True)
    t, both = _offsets(True, True)
    w = (t > 16) & (t < 26)
    assert np.mean(both[w]) < 0.6 * np.mean(ci[w])
    assert both[(t > 18) & (t < 40)].max() < 0.4


def test_the_trim_integrates_the_low_passed_offset_and_holds_when_it_should():
    c = DeliveryCentring(DeliveryControl(centre_tau_s=3.0))
    _feed(c, 0.0, 5.0, np.array([0.5, 0.0, 0.0]))
    held = c.trim_m.copy()
    assert -0.9 < held[0] < -0.4 and held[1] == 0.0 and held[2] == 0.0
    for kw in (dict(seen=False), dict(carrying=False), dict(kind="lift"), dict(kind="goto", vel=(1.0, 0.0, 0.0)),
               dict(kind="release")):
        _feed(c, 5.0, 7.0, np.array([0.5, 0.0, 0.0]), **kw)
        assert np.array_equal(c.trim_m, held), kw              # payload unseen, not carrying, fast, other goals
    # back: the low-pass restarts at the first sample (no integration on it), then it integrates again
    ref = _ref(7.0)
    c.update(ref, "lower", ref.payload_ref_m + [0.5, 0.0, 0.0], True)
    assert np.array_equal(c.trim_m, held)
    _feed(c, 7.02, 8.0, np.array([0.5, 0.0, 0.0]))
    assert c.trim_m[0] < held[0] - 0.1


def test_the_trim_is_clipped_and_goes_against_the_offset():
    c = DeliveryCentring(DeliveryControl(centre_tau_s=2.0, centre_max_m=1.2))
    _feed(c, 0.0, 60.0, np.array([5.0, 5.0, 0.0]), kind="hold")
    assert math.hypot(*c.trim_m[:2]) == pytest.approx(1.2, abs=1e-9)
    assert c.trim_m[0] == pytest.approx(c.trim_m[1]) and c.trim_m[0] < 0


def test_the_altitude_trim_goes_down_only_and_only_when_asked():
    down = DeliveryCentring(DeliveryControl(centre_tau_s=2.0, descend_max_m=0.8))
    _feed(down, 0.0, 30.0, np.array([0.0, 0.0, 2.0]))           # the payload hangs 2 m above its reference
    assert down.trim_m[2] == pytest.approx(-0.8, abs=1e-9)
    _feed(down, 30.0, 60.0, np.array([0.0, 0.0, -0.5]))         # below it (resting on the ground): back up to 0
    assert down.trim_m[2] == 0.0
    flat = DeliveryCentring(DeliveryControl(centre_tau_s=2.0))
    _feed(flat, 0.0, 30.0, np.array([0.0, 0.0, 2.0]))
    assert flat.trim_m[2] == 0.0


def test_the_flown_reference_moves_the_formation_centre_and_keeps_the_payload_point():
    c = DeliveryCentring(DeliveryControl(centre_tau_s=2.0, descend_max_m=1.0))
    ref0 = _ref(0.0)
    assert c.update(ref0, "lower", None, True) is ref0          # no trim yet: the planned sample itself
    out = _feed(c, 0.0, 10.0, np.array([1.0, -0.5, 1.0]))
    tr = c.trim_m
    assert tr[0] < -0.5 and tr[1] > 0.25 and tr[2] < -0.5
    ref = _ref(round(10.0 - DT, 9))
    np.testing.assert_allclose(out.q0_m, ref.q0_m + tr, atol=1e-12)
    np.testing.assert_allclose(out.payload_ref_m, ref.payload_ref_m + [0.0, 0.0, tr[2]], atol=1e-12)
    np.testing.assert_array_equal(out.q0_vel_m_s, ref.q0_vel_m_s)


def test_descend_needs_centring_and_the_default_is_off():
    with pytest.raises(ValueError, match="descend_max_m needs centre_tau_s"):
        DeliveryControl(descend_max_m=1.0)
    m = make_mission(n=4)
    assert m.controller.delivery.centre_tau_s is None
    assert Agent(m, 1, FakeLink())._centring is None


class _BiasedStub(StubPerception):
    """The payload hangs under this robot as designed, plus a steady horizontal offset."""

    def __init__(self, *a, bias_m):
        super().__init__(*a)
        self.bias = np.asarray(bias_m, float)

    def update(self, frame, pos, vel=None, t_s=None):
        out = super().update(frame, pos, vel, t_s)
        out.payload_position_m = out.payload_position_m + self.bias
        return out


class _StampedLink(FakeLink):
    """FakeLink whose position samples carry the vehicle's clock (the agent can tell their age)."""

    def vehicle_clock_offset_s(self):
        return 0.0

    def poll(self, now_s):
        super().poll(now_s)
        if self.heartbeat:
            self.telemetry.position_time_boot_ms = int(round(now_s * 1e3))


def test_an_agent_trims_its_own_reference_and_holds_it_while_its_link_is_lost():
    m = make_mission(n=4, controller={"transport_start_s": 10.0, "type": "formation",
                                      "additions": {"centre_integral": False},
                                      "delivery": {"centre_tau_s": 3.0, "centre_max_m": 2.0}})
    link = _StampedLink(start=(1.4, 0.0, 0.0))
    a = Agent(m, 1, link, perception=_BiasedStub(build_plan(m, 1).design, 0, m, bias_m=(1.5, 0.0, 0.0)))
    t = run(a, link, 0.0, 20.0)
    assert a.phase == Phase.TRANSPORT and a.ref.status.kind == "hold"
    t = run(a, link, t, 45.0)
    trim = a._centring.trim_m.copy()
    assert -2.0 <= trim[0] < -1.2 and abs(trim[1]) < 0.1
    # the robot flies the trimmed reference (the status keeps the planned one), and has moved so far
    # against the offset that the payload it perceives is back on the planned payload point
    np.testing.assert_allclose(a._ref_now.q0_m, a.status.reference.q0_m + trim, atol=1e-9)
    assert float(link.pos[0]) - float(a.status.position_ref_m[0]) == pytest.approx(-1.5, abs=0.2)
    link.heartbeat = False                  # link lost: once the own state is CENTRING_STATE_AGE_S old, nothing integrates
    t = run(a, link, t, t + 0.6)
    held = a._centring.trim_m.copy()
    assert np.abs(held - trim).max() < 0.05
    run(a, link, t, 52.0)
    assert a.phase == Phase.LINK_LOST and np.array_equal(a._centring.trim_m, held)
