"""`controller.offboard_reentry_warm`: the outer loop resumes after an autopilot hold from the own
present state with its slow integrals as at the hold's start, and is not reset when the heartbeat
confirms OFFBOARD (docs/CONTROL.md "The law's re-entry after a hold")."""
from __future__ import annotations

import numpy as np
import pytest

from flightstack.agent import Agent
from flightstack.phases import Phase
from tests.test_agent import OutageLink, _stub, run
from tests.test_handover_ring import FAULTS_GAINS, _hanging, _robot1
from tests.pointmass import make_mission


def test_resume_keeps_the_slow_integrals_and_starts_the_robot_spring_at_rest():
    c = _robot1(FAULTS_GAINS)
    obs, ref = _hanging(c, float(c.design.radius_m[0]), rise_m=0.0)
    c.reset()
    c.compute(obs, ref)
    st = c.state[0]
    st["hold_n"], st["hold_hor_n"], st["centre_m"], st["yield_i_m"] = 6.0, (1.5, -0.5), (0.2, 0.1), 0.0
    high, _ = _hanging(c, float(c.design.radius_m[0]), rise_m=0.6)     # the robot 0.6 m higher after its hold
    c.resume(high, ref, True)
    t = c.compute(high, ref).terms
    np.testing.assert_allclose(t["spring_robot"], 0.0, atol=1e-9)      # force-free at the present distance
    assert t["hold"][2] == 6.0 and list(t["hold"][:2]) == [1.5, -0.5]
    st = c.state[0]
    assert list(st["centre_m"]) == [0.2, 0.1]
    c.reset()
    cold = c.compute(high, ref).terms
    assert cold["spring_robot"][2] < -5.0 and cold["hold"][2] == 0.0   # cold: pulled back down, the hold lost
    # a later call of the same hold (first=False) restores the integrals of the first, not its own
    c.state[0]["hold_n"] = 6.0
    c.resume(high, ref, True)
    c.state[0]["hold_n"] = 9.0                                           # wound up while the autopilot held
    c.resume(high, ref, False)
    assert c.state[0]["hold_n"] == 6.0
    # hold_begins (the own state went stale) keeps the integrals the law had then, not those it
    # wound up since on a predicted own state; hold_cancel forgets them
    c.state[0]["hold_n"] = 4.0
    c.hold_begins()
    c.state[0]["hold_n"] = 9.0
    c.resume(high, ref, True)
    assert c.state[0]["hold_n"] == 4.0
    c.hold_begins()
    c.hold_cancel()
    c.state[0]["hold_n"] = 9.0
    c.resume(high, ref, True)
    assert c.state[0]["hold_n"] == 9.0


@pytest.mark.parametrize("warm", [False, True])
def test_the_agent_resumes_the_law_warm_and_does_not_reset_it(warm):
    """A 2 s outage in the carry (FakeLink: HOLD after 0.5 s without setpoints), fast re-entry."""
    m = make_mission(n=4, controller={"transport_start_s": 10.0, "offboard_reentry": True,
                                      "offboard_reentry_fast": True, "offboard_reentry_warm": warm})
    link = OutageLink(start=(1.4, 0.0, 0.0))
    a = Agent(m, 1, link, perception=_stub(m))
    t = run(a, link, 0.0, 20.0)
    assert a.phase == Phase.TRANSPORT and link.mode == "OFFBOARD"
    calls = {"reset": 0, "first": 0, "later": 0, "begins": 0}
    reset, resume, begins = a.ctrl.reset, a.ctrl.resume, a.ctrl.hold_begins

    def counted_begins():
        calls["begins"] += 1
        begins()

    def counted_reset():
        calls["reset"] += 1
        reset()

    def counted_resume(obs, ref, first):
        calls["first" if first else "later"] += 1
        resume(obs, ref, first)
    a.ctrl.reset, a.ctrl.resume, a.ctrl.hold_begins = counted_reset, counted_resume, counted_begins
    link.down = True
    t = run(a, link, t, t + 2.0)
    assert link.mode == "HOLD"
    link.down = False
    t = run(a, link, t, t + 3.0)
    assert a.phase == Phase.TRANSPORT and link.mode == "OFFBOARD"
    if warm:
        assert calls == {"reset": 0, "first": 1, "later": calls["later"], "begins": 1} and 1 <= calls["later"] <= 10
    else:
        assert calls == {"reset": 1, "first": 0, "later": 0, "begins": 0}
