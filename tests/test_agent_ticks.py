"""The agent's tick (poll -> perceive -> decide) and its phase timetable on the fake link of
tests/test_agent.py: which own state and which frame perception gets, one observation per
tick, the exact times of every phase change, the typed status and close()."""
from __future__ import annotations

import numpy as np
import pytest

from flightstack.control import make_reference
from flightstack.phases import AgentStatus, Phase
from flightstack.plan import build_plan
from mission.schema import ReleaseEvent
from protocol.messages import SensorFrame
from tests.test_agent import EPOCH, make_agent, run


class Recorder:
    """Wraps the stub perception: records every update and observation call."""

    def __init__(self, inner):
        self.inner = inner
        self.updates = []           # (frame, own position, t_s)
        self.observations = 0

    def update(self, frame, pos, vel=None, t_s=None):
        self.updates.append((frame, np.array(pos, dtype=float), t_s))
        out = self.inner.update(frame, pos, vel, t_s=t_s)
        inner_obs = out.observation

        def observation(p, v):
            self.observations += 1
            return inner_obs(p, v)
        out.observation = observation
        return out


def _recording_agent(**kw):
    m, link, a = make_agent(**kw)
    rec = Recorder(a.perception)
    a.perception = rec
    return m, link, a, rec


def test_perception_places_this_ticks_frame_with_this_ticks_own_state():
    """In TRANSPORT the fake vehicle moves at every poll; a frame handed over before step(t)
    is placed with the position polled at t (not the one of t - 0.02), the newest of two
    frames wins, and a tick without a frame coasts to mission time t."""
    m, link, a, rec = _recording_agent()
    run(a, link, 0.0, 20.0)
    assert a.phase == Phase.TRANSPORT
    rec.updates.clear()
    rec.observations = 0
    t, stale, fresh = 20.0, [], []
    for k in range(20):
        old = link.pos.copy()
        if k % 4 == 3:                      # no frame this tick
            frames = []
        elif k % 4 == 2:                    # two frames arrived since the last step: the newer counts
            frames = [SensorFrame(t_s=t - 0.01), SensorFrame(t_s=t)]
        else:
            frames = [SensorFrame(t_s=t)]
        for fr in frames:
            a.on_sensors(fr)
        a.step(t)
        frame, pos, t_s = rec.updates[-1]
        assert len(rec.updates) == k + 1                        # one perception update per tick
        np.testing.assert_array_equal(pos, link.telemetry.position_m)   # polled at t
        stale.append(float(np.linalg.norm(pos - old)))
        fresh.append(float(np.linalg.norm(pos - link.pos)))
        if frames:
            assert frame is frames[-1] and t_s is None
        else:
            assert frame is None and t_s == pytest.approx(t, abs=1e-6)   # coasting at mission time
        t = round(t + 0.02, 6)
    assert rec.observations == 20                               # the observation is built once per tick
    assert max(fresh) == 0.0 and min(stale) > 1e-4              # the robot moved between ticks


def test_a_frame_without_own_position_is_dropped_and_the_law_does_not_fly():
    m, link, a, rec = _recording_agent()
    run(a, link, 0.0, 20.0)
    n_sent, n_upd = len(link.sent), len(rec.updates)
    link.heartbeat = False                   # the fake link stops refreshing telemetry ...
    link.telemetry.position_m = np.full(3, np.nan)   # ... and our estimate is gone
    a.on_sensors(SensorFrame(t_s=20.0))
    a.step(20.0)
    assert len(rec.updates) == n_upd and len(link.sent) == n_sent
    link.heartbeat = True
    a.step(20.02)                            # the old frame is not replayed
    assert rec.updates[-1][0] is None and len(link.sent) == n_sent + 1


def test_phase_timetable_on_the_fake_link():
    """Every phase change at its tick (0.02 s grid): arm at the 2nd tick, AUTO.TAKEOFF to
    takeoff_alt_m at 1 m/s from the 4th tick, a 0.5 s setpoint stream before OFFBOARD, RELEASE at
    the reference's release marker, CLEAR for the 3.61 m ramp at 1.5 m/s, the 5 s hold, LAND at
    1 m/s from 7.27 m."""
    goals = [{"type": "lift", "altitude_m": 3.0}, {"type": "release"}, {"type": "hold", "duration_s": 5.0},
             {"type": "land"}]
    m, link, a = make_agent(goals=goals)
    run(a, link, 0.0, 40.0)
    changes = [(t, text) for t, text in a.status.events if " -> " in text]
    ref = make_reference(build_plan(m, 1))

    def mission_time(t):                    # the fake link's SYSTEM_TIME: whole microseconds
        return int((EPOCH + t) * 1e6) * 1e-6 - m.controller.epoch_unix_s
    t_rel = next(t for t in np.round(np.arange(0.0, 30.0, 0.02), 6)
                 if ref.sample(mission_time(t)) and ref.status.release_reached)
    assert a.plan.takeoff_alt_m == pytest.approx(2.0912315, abs=1e-6)
    t_up = 0.06 + np.ceil((a.plan.takeoff_alt_m - 1e-9) / 0.02) * 0.02      # the tick the climb ends
    expected = [(0.0, "init -> arming"), (0.04, "arming -> takeoff"), (t_up, "takeoff -> offboard_start"),
                (t_up + 0.52, "offboard_start -> transport"), (t_rel, "transport -> release"),
                (t_rel + 0.02, "release -> clear"), (17.84, "clear -> hold_clear"),
                (t_rel + 5.0, "hold_clear -> land"), (27.64, "land -> done")]
    assert [x for _, x in changes] == [x for _, x in expected]
    np.testing.assert_allclose([t for t, _ in changes], [t for t, _ in expected], atol=1e-6)
    assert t_up == pytest.approx(2.16) and t_rel == pytest.approx(15.40)
    # the clear ramp: 3 m out along the bearing away from the payload, 2 m up, 1.5 m/s
    clear = a._clear
    np.testing.assert_allclose(clear.target_m - clear.start_m, [3.0, 0.0, 2.0], atol=1e-9)
    assert 17.84 - (t_rel + 0.02) >= np.hypot(3.0, 2.0) / 1.5
    st = a.status
    assert st.done and st.phase is Phase.DONE and not link.armed


def test_status_is_strictly_typed_and_close_closes_the_link():
    m, link, a = make_agent()
    st = a.status
    assert isinstance(st, AgentStatus) and not st.done and st.position_ref_m is None
    with pytest.raises(AttributeError):
        st.ref_m = np.zeros(3)               # no attributes beyond the declared fields
    run(a, link, 0.0, 12.0)
    for v in (st.position_ref_m, st.payload_ref_m, st.virtual_node_m):
        assert isinstance(v, np.ndarray) and v.shape == (3,)
    np.testing.assert_allclose(st.position_ref_m - st.payload_ref_m, a.plan.slot_offset_m)
    assert all(isinstance(t, float) and isinstance(x, str) for t, x in st.events)
    closed = []
    link.close = lambda: closed.append(True)
    a.close()
    assert closed == [True]


def test_events_for_other_robots_or_other_kinds_are_not_ours():
    m, link, a = make_agent()
    assert a.on_event(ReleaseEvent(type="release", t_s=5.0, robot=2)) is False
    assert a.on_event(ReleaseEvent(type="release", t_s=5.0, robot=1)) is True


def test_join_holds_the_hook_up_point_until_the_cable_is_on_then_flies_the_law():
    from flightstack.manoeuvres import HookUp
    m, link, a, rec = _recording_agent(robots_list=[{"attached": False}, {}, {}, {}],
                                       events=[{"type": "join", "t_s": 20.0, "robot": 1}])
    hooked = {"on": False}
    inner = rec.inner.update

    def update(frame, pos, vel=None, t_s=None):
        out = inner(frame, pos, vel, t_s=t_s)
        out.attached = hooked["on"]
        return out
    rec.inner.update = update
    run(a, link, 0.0, 20.0)
    assert a.phase == Phase.TRANSPORT and not a.status.attached
    assert a.on_event(m.events[0]) is True
    sent = []
    link_send = link.send_setpoint

    def spy(now_s, **kw):
        sent.append((now_s, kw))
        link_send(now_s, **kw)
    link.send_setpoint = spy
    rec.observations = 0
    t = run(a, link, 20.0, 22.0)
    hook_up = HookUp(a.plan)
    assert len(sent) == 100 and all(kw.get("acceleration_m_s2") is None for _, kw in sent)
    # the last hook-up setpoint: the point for the robot's position and payload estimate of that tick
    here = link.telemetry.position_m
    exp = hook_up.setpoint(here, a._perc.payload_position_m).position_m
    np.testing.assert_allclose(sent[-1][1]["position_m"], exp, atol=1e-12)
    hooked["on"] = True
    run(a, link, t, t + 0.3)            # (the stub's cable pulls nothing: keep it short of any reaction)
    assert a.phase == Phase.TRANSPORT and a.status.attached and any(text == "joined: cable hooked" for _, text in a.status.events), a.status.events[-6:]
    assert all(kw.get("acceleration_m_s2") is not None for _, kw in sent[100:]) and len(sent) == 115
    assert rec.observations == 115                  # one per tick, also on the tick the cable came on
