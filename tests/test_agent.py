"""Agent phase machine against a fake PX4-like link: start-up, offboard, release, clear, land,
failsafes (autopilot leaves OFFBOARD, heartbeat loss) and the status it publishes."""
from __future__ import annotations

import numpy as np

from flightstack.agent import Agent
from flightstack.link.base import AutopilotLink, LinkTelemetry, PendingCommand
from flightstack.perception.facade import PerceptionOutput
from flightstack.phases import Phase
from flightstack.plan import build_plan
from mission.schema import ReleaseEvent
from tests.pointmass import make_mission

EPOCH = 1_735_689_600.0


class FakeLink(AutopilotLink):
    """A PX4-ish vehicle behind the link: arms when armable, AUTO.TAKEOFF climbs at 1 m/s and
    then holds, OFFBOARD only with a fresh setpoint stream (falls back to HOLD after 0.5 s without
    setpoints), acceleration setpoints integrate a point mass, LAND descends and disarms."""

    def __init__(self, start=(1.2, 0.0, 0.0)):
        self.telemetry = LinkTelemetry()
        self.pos = np.array(start, float)
        self.vel = np.zeros(3)
        self.mode, self.armed, self.t = "HOLD", False, 0.0
        self.target_alt = None
        self.sp = None
        self.sp_t = -1e9
        self.sent = []                 # (t, kind) of setpoints
        self.commands = []             # (t, name)
        self.heartbeat = True
        self.gripper_open = False

    def _ack(self, now, name, ok=True):
        self.commands.append((now, name))
        return PendingCommand(name=name, sent_t_s=now, result=0 if ok else 4, done=True)

    def poll(self, now_s):
        dt, self.t = now_s - self.t, now_s
        if getattr(self, "dead", False):            # all motors failed: free fall, setpoints ignored
            self.vel[2] -= 9.81 * dt
            self.pos += self.vel * dt
        elif self.armed:
            if self.mode == "TAKEOFF":
                self.pos[2] = min(self.target_alt, self.pos[2] + dt)
                if self.pos[2] >= self.target_alt:
                    self.mode = "HOLD"
            elif self.mode == "OFFBOARD":
                if now_s - self.sp_t > 0.5:
                    self.mode = "HOLD"              # offboard loss failsafe (COM_OF_LOSS_T)
                elif self.sp.get("acceleration_m_s2") is not None:
                    self.vel += np.asarray(self.sp["acceleration_m_s2"]) * dt
                    self.pos += self.vel * dt
                elif self.sp.get("position_m") is not None:
                    self.pos = 0.9 * self.pos + 0.1 * np.asarray(self.sp["position_m"])
            elif self.mode == "LAND":
                self.pos[2] = max(0.0, self.pos[2] - dt)
                if self.pos[2] == 0.0:
                    self.armed = False
            if self.mode in ("HOLD", "LAND"):
                self.vel[:] = 0.0
        t = self.telemetry
        if self.heartbeat:
            t.heartbeat_t_s = now_s
            t.position_m, t.velocity_m_s = self.pos.copy(), self.vel.copy()
            t.armed, t.mode, t.armable = self.armed, self.mode, True
            t.landed = "IN_AIR" if self.armed and self.pos[2] > 0.05 else "ON_GROUND"
            t.gnss_time_us, t.gnss_time_rx_t_s = int((EPOCH + now_s) * 1e6), now_s

    def command_arm(self, now_s, arm=True, force=False):
        self.armed = arm
        return self._ack(now_s, "arm")

    def command_takeoff(self, now_s, altitude_m=None):
        self.mode, self.target_alt = "TAKEOFF", altitude_m
        return self._ack(now_s, "takeoff")

    def command_land(self, now_s):
        self.mode = "LAND"
        return self._ack(now_s, "land")

    def command_hold(self, now_s):
        self.mode = "HOLD"
        return self._ack(now_s, "hold")

    def command_offboard(self, now_s):
        ok = now_s - self.sp_t < 0.2
        if ok:
            self.mode = "OFFBOARD"
        return self._ack(now_s, "offboard", ok)

    def command_gripper(self, now_s, release=True):
        self.gripper_open = release
        return self._ack(now_s, "gripper")

    def send_setpoint(self, now_s, *, position_m=None, velocity_m_s=None, acceleration_m_s2=None,
                      yaw_rad=None, yaw_rate_rad_s=None):
        self.sp = dict(position_m=position_m, acceleration_m_s2=acceleration_m_s2)
        self.sp_t = now_s
        self.sent.append((now_s, "acc" if acceleration_m_s2 is not None else "pos"))


class StubPerception:
    """The payload hangs where the design puts it under this robot; the cable pulls its share."""

    def __init__(self, agent_design, i, mission):
        self.d, self.i, self.m = agent_design, i, mission

    def update(self, frame, pos, vel=None, t_s=None):
        d, i = self.d, self.i
        off = np.array([d.radius_m[i] * np.cos(d.azimuth_rad[i]), d.radius_m[i] * np.sin(d.azimuth_rad[i]),
                        d.robot_altitude_above_payload_m(i)])
        pay = np.asarray(pos) - off
        pay[2] = max(pay[2], d.half_height_m)
        u = (pay + [0, 0, d.half_height_m]) - (np.asarray(pos) - [0, 0, d.hook_below_m])
        u /= np.linalg.norm(u)
        f = d.nominal_tension_n(i, 0.0) * u
        return PerceptionOutput(t_s=t_s or 0.0, payload_position_m=pay, payload_velocity_m_s=np.zeros(3),
                                cable_force_n=f, attached=True)


def make_agent(**kw):
    m = make_mission(n=4, controller={"transport_start_s": 10.0, **kw.pop("controller", {})}, **kw)
    link = FakeLink(start=(1.4, 0.0, 0.0))
    a = Agent(m, 1, link, perception=_stub(m))
    return m, link, a


def _stub(m):
    return StubPerception(build_plan(m, 1).design, 0, m)


def run(agent, link, t0, t1, dt=0.02, hook=None):
    t = t0
    while t < t1:
        if hook:
            hook(t)
        agent.step(t)
        t = round(t + dt, 6)
    return t


def test_start_up_to_transport_then_release_clear_and_land():
    m, link, a = make_agent(goals=[{"type": "lift", "altitude_m": 3.0}, {"type": "release"},
                                   {"type": "hold", "duration_s": 5.0}, {"type": "land"}])
    seen = []
    run(a, link, 0.0, 60.0, hook=lambda t: seen.append(a.phase) if not seen or seen[-1] != a.phase else None)
    order = [Phase.INIT, Phase.ARMING, Phase.TAKEOFF, Phase.OFFBOARD_START, Phase.TRANSPORT,
             Phase.RELEASE, Phase.CLEAR, Phase.HOLD_CLEAR, Phase.LAND, Phase.DONE]
    assert seen == order
    # take-off altitude: just below taut cables (design height - takeoff_slack)
    assert abs(a.plan.takeoff_alt_m - (0.125 + a.plan.slot_offset_m[2] - 0.35)) < 1e-9
    names = [c for _, c in link.commands]
    assert names[:3] == ["arm", "takeoff", "offboard"] and "gripper" in names and names[-1] == "land"
    assert link.gripper_open and not link.armed
    # during TRANSPORT only acceleration setpoints are streamed, at the control rate
    acc_t = np.array([t for t, k in link.sent if k == "acc"])
    assert abs(np.median(np.diff(acc_t)) - 0.02) < 1e-9
    st = a.status
    assert st.phase == Phase.DONE and st.payload_ref_m is not None and st.position_ref_m is not None
    assert np.allclose(st.payload_ref_m[2], 3.0)


def test_release_event_mid_flight_opens_gripper_and_leaves_the_formation():
    m, link, a = make_agent(events=[{"type": "release", "t_s": 20.0, "robot": 1}])
    run(a, link, 0.0, 20.0)
    assert a.phase == Phase.TRANSPORT
    ev = m.events[0]
    assert a.on_event(ev) is True
    x0 = link.pos.copy()
    run(a, link, 20.0, 45.0)
    assert link.gripper_open
    # flew out beyond the others' perception range (LiDAR 8 m) and landed there
    assert np.linalg.norm(link.pos[:2] - x0[:2]) > 8.0
    assert a.phase == Phase.DONE
    # an event for another robot is not ours
    assert a.on_event(ReleaseEvent(type="release", t_s=20.0, robot=2)) is False


def test_autopilot_failsafe_is_not_fought_without_reentry():
    m, link, a = make_agent()
    run(a, link, 0.0, 20.0)
    assert a.phase == Phase.TRANSPORT
    link.mode = "HOLD"                  # the autopilot decided (e.g. a failsafe)
    n_cmd = len(link.commands)
    t = run(a, link, 20.0, 30.0)
    assert a.phase == Phase.FAILSAFE
    assert len(link.commands) == n_cmd                      # no OFFBOARD re-request
    assert not [s for s in link.sent if s[0] > 20.1]        # setpoint stream stopped
    link.mode = "LAND"
    run(a, link, t, 45.0)
    assert a.phase == Phase.DONE                            # followed the autopilot's landing


def test_reentry_when_the_mission_allows_it():
    m, link, a = make_agent(controller={"offboard_reentry": True})
    run(a, link, 0.0, 20.0)
    link.mode = "HOLD"
    run(a, link, 20.0, 25.0)
    assert a.phase == Phase.TRANSPORT and link.mode == "OFFBOARD"
    assert [c for t, c in link.commands if t > 20.0] == ["offboard"]


def test_heartbeat_loss_stops_streaming_then_recovers():
    m, link, a = make_agent(controller={"offboard_reentry": True})
    run(a, link, 0.0, 20.0)
    link.heartbeat = False
    run(a, link, 20.0, 26.0)
    assert a.phase == Phase.LINK_LOST
    assert not [s for s in link.sent if s[0] > 23.1]        # nothing after the 3 s timeout
    assert link.mode == "HOLD"                               # the vehicle's offboard-loss failsafe
    link.heartbeat = True
    run(a, link, 26.0, 32.0)
    assert a.phase == Phase.TRANSPORT and link.mode == "OFFBOARD"


def test_transport_holds_the_design_slot():
    m, link, a = make_agent()
    run(a, link, 0.0, 40.0)
    st = a.status
    assert st.phase == Phase.TRANSPORT
    assert np.all(np.isfinite(st.a_cmd_m_s2)) and st.virtual_node_m is not None
    # virtual node on the node layer q_0 z, tension estimate published
    assert abs(st.virtual_node_m[2] - st.reference.q0_m[2]) < 1e-9
    assert st.tension_n > 5.0


def test_a_falling_robot_sheds_its_cable_and_a_descending_one_does_not():
    """Motors dead at 20 s: the vehicle's own estimate sinks past 3 m/s at ~20.31 s; the gripper
    opens FALL_DETECT_S (0.2 s) later. Lowering at the reference's speed never triggers it."""
    m, link, a = make_agent()
    run(a, link, 0.0, 20.0)
    assert a.phase == Phase.TRANSPORT and not link.gripper_open
    link.dead = True
    t_open = []
    run(a, link, 20.0, 21.5, hook=lambda t: (link.gripper_open and not t_open and t_open.append(t)))
    assert link.gripper_open and t_open and 20.45 <= t_open[0] <= 20.6, t_open
    assert any("falling" in text for _, text in a.status.events)
    # the same descent with the reaction switched off: the cable stays hooked
    m, link, a = make_agent(controller={"fall_release_speed_m_s": None})
    run(a, link, 0.0, 20.0)
    link.dead = True
    run(a, link, 20.0, 21.5)
    assert not link.gripper_open and a.phase == Phase.TRANSPORT
    # a healthy robot descending at 1.5 m/s (faster than the paper's 1 m/s) keeps its cable
    m, link, a = make_agent()
    run(a, link, 0.0, 20.0)
    link.vel[2] = -1.5
    run(a, link, 20.0, 21.0, hook=lambda t: link.vel.__setitem__(2, -1.5))
    assert not link.gripper_open


def test_agent_warns_once_per_foreign_source_commanding_its_vehicle():
    from flightstack.link.base import ForeignSource
    m, link, a = make_agent()
    seen = []
    link.foreign_sources = lambda: list(seen)
    run(a, link, 0.0, 3.0)
    assert not [t for t, e in a.status.events if "MAVLink source" in e]
    seen.append(ForeignSource(sysid=42, compid=190, first_t_s=3.0, last_t_s=3.0, count=1, evidence="ack"))
    run(a, link, 3.0, 8.0)
    seen.append(ForeignSource(sysid=7, compid=1, first_t_s=8.0, last_t_s=8.0, count=2, evidence="command"))
    run(a, link, 8.0, 12.0)
    warn = [(t, e) for t, e in a.status.events if "MAVLink source" in e]
    assert [e.split("source ")[1].split(" ")[0] for _, e in warn] == ["42/190", "7/1"]   # once each
    assert 3.0 <= warn[0][0] <= 4.0 and 8.0 <= warn[1][0] <= 9.0                      # within a second


class OutageLink(FakeLink):
    """FakeLink whose radio can drop both ways (`down`): no telemetry, heartbeat or state in, no
    setpoint or command out; the own state carries its receive time (state_age_s)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.down = False
        self.state_t = float("nan")

    def poll(self, now_s):
        self.heartbeat = not self.down and (int(now_s) != int(now_s - 0.02))   # heartbeats at 1 Hz
        super().poll(now_s)
        if not self.down:
            self.state_t = now_s
            self.telemetry.position_m, self.telemetry.velocity_m_s = self.pos.copy(), self.vel.copy()

    def state_age_s(self, now_s):
        return now_s - self.state_t

    def send_setpoint(self, now_s, **kw):
        if not self.down:
            super().send_setpoint(now_s, **kw)

    def command_offboard(self, now_s):
        if self.down:
            return PendingCommand(name="offboard", sent_t_s=now_s)      # never answered
        return super().command_offboard(now_s)


def _outage(fast: bool, down_s: float = 2.0):
    """A 2 s outage both ways in the carry (the vehicle holds after 0.5 s): the time from the
    link's return to OFFBOARD again, and the agent's phase at the end."""
    m = make_mission(n=4, controller={"transport_start_s": 10.0, "offboard_reentry": True,
                                      "offboard_reentry_fast": fast})
    link = OutageLink(start=(1.4, 0.0, 0.0))
    a = Agent(m, 1, link, perception=_stub(m))
    t = run(a, link, 0.0, 20.0)
    assert a.phase == Phase.TRANSPORT and link.mode == "OFFBOARD"
    link.down = True
    t = run(a, link, t, t + down_s)
    assert link.mode == "HOLD"
    link.down = False
    back, t_off = t, None
    while t < back + 5.0:
        t = run(a, link, t, t + 0.02)
        if t_off is None and link.mode == "OFFBOARD":
            t_off = t
    return t_off - back, a.phase


def test_fast_reentry_after_an_outage_needs_no_heartbeat():
    for down_s in (2.0, 2.3):               # the link back with a heartbeat, and between two
        slow, ph = _outage(False, down_s)
        assert ph == Phase.TRANSPORT and slow > 0.45     # the next heartbeat (1 Hz) + 0.5 s of stream
        fast, ph = _outage(True, down_s)
        assert ph == Phase.TRANSPORT and fast < 0.15     # one streamed setpoint (0.1 s), then OFFBOARD
