"""RobotPlan: built once per robot, the one formation design the reference, the outer loop and
the agent share; its numbers from the mission."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import flightstack.control.design as design_mod
from flightstack.agent import Agent
from flightstack.control import make_controller, make_reference
from flightstack.plan import RobotPlan, build_plan
from tests.pointmass import make_mission
from tests.test_agent import FakeLink, StubPerception, run


def test_plan_numbers_from_the_mission():
    m = make_mission(n=4, mass_kg=4.0, cable_m=2.5, ring_m=1.4,
                     robots_list=[{}, {"perception_range_m": 3.0, "controller": {"k_i": 5.0}}, {}, {}],
                     controller={"fall_release_speed_m_s": 2.5, "takeoff_slack_m": 0.4})
    p = build_plan(m, 2)
    assert isinstance(p, RobotPlan) and p.robot == 2 and p.index == 1
    assert p.perception_range_m == 3.0 and build_plan(m, 1).perception_range_m == 8.0
    assert p.gains["k_i"] == 5.0 and build_plan(m, 1).gains["k_i"] == 20.0
    # ring of 4 at 1.4 m: robot 2 due north; cable 2.5 m -> vertical hook-to-hook sqrt(2.5^2 - 1.4^2)
    v = math.sqrt(2.5 ** 2 - 1.4 ** 2)
    assert p.bearing_rad == pytest.approx(math.pi / 2) and p.design_radius_m == pytest.approx(1.4)
    np.testing.assert_allclose(p.slot_offset_m, [0.0, 1.4, 0.125 + v + p.design.hook_below_m], atol=1e-12)
    # take-off: payload centre on the ground (0.125) + slot height - slack
    assert p.takeoff_alt_m == pytest.approx(0.125 + p.slot_offset_m[2] - 0.4, abs=1e-12)
    # equal robots share the 4 kg payload equally; the cable carries share * L / v
    w = 4.0 * m.world.gravity_m_s2
    assert p.nominal_tension_at(0.0) == pytest.approx(w / 4 * 2.5 / v, rel=1e-12)
    assert p.fall_release_speed_m_s == 2.5 and p.cable_length_m == 2.5 and p.attached_at_start
    assert p.epoch_unix_s == m.controller.epoch_unix_s and p.control_rate_hz == 50.0


def test_nominal_tension_follows_only_the_robots_own_planned_release():
    m = make_mission(n=4, events=[{"type": "release", "t_s": 30.0, "robot": 4}])
    p4 = build_plan(m, 4)                  # robot 4 is told it releases: its share drops to 0
    assert p4.nominal_tension_at(29.99) > 5.0 and p4.nominal_tension_at(30.0) == 0.0
    p = build_plan(m, 1)                   # robot 1 is not told (it must notice): share unchanged
    assert p.nominal_tension_at(30.0) == p.nominal_tension_at(29.99) == p4.nominal_tension_at(29.99)
    assert p.nominal_tension_n[1] == () and p.mission.events == []


def test_plan_is_frozen():
    p = build_plan(make_mission(n=3), 1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.takeoff_alt_m = 1.0
    with pytest.raises(ValueError):
        p.slot_offset_m[0] = 1.0
    with pytest.raises(TypeError):
        p.gains["k_i"] = 1.0
    with pytest.raises(ValueError):
        build_plan(make_mission(n=3), 4)


def test_the_design_is_computed_once_per_agent(monkeypatch):
    """One formation_design call for agent + outer loop + reference, none while flying (the
    old agent computed it three times, reconciled through a hash-keyed cache)."""
    calls = []
    real = design_mod.formation_design

    def counting(*args, **kw):
        calls.append(args[0])
        return real(*args, **kw)
    monkeypatch.setattr(design_mod, "formation_design", counting)
    monkeypatch.setattr("flightstack.plan.formation_design", counting)
    for kind in ("dissipative", "formation", "payload_leader"):
        calls.clear()
        m = make_mission(n=4, controller={"type": kind, "transport_start_s": 10.0})
        link = FakeLink(start=(1.4, 0.0, 0.0))
        a = Agent(m, 1, link, perception=StubPerception(real(m, 10.0, 10.0), 0, m))
        assert len(calls) == 1, kind
        assert a.ctrl.design is a.plan.design, kind
        assert a.ref.node_offset_m == a.plan.design.node_offset_m
        run(a, link, 0.0, 14.0)
        assert len(calls) == 1 and a.phase.value == "transport", kind


def test_factories_use_the_plans_design():
    m = make_mission(n=5)
    p = build_plan(m, 3)
    c = make_controller(p)
    assert c.design is p.design and c.robot == 3
    r = make_reference(p)
    s = r.sample(0.0)
    np.testing.assert_allclose(s.q0_m - s.payload_ref_m, [0.0, 0.0, p.design.node_offset_m])
    bad = dataclasses.replace(p, controller_type="pid")
    with pytest.raises(ValueError):
        make_controller(bad)
