"""SimulatedSwarm (sim/swarm.py) and its mission events (sim/swarm_events.py): the real swarm
for a few ticks on hover_short (robots on the ground), the event rules on a stub world."""
from __future__ import annotations

import socket
import types

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import common as M

from mission import MISSION_DIR
from mission.loader import parse_mission
from mission.schema import JoinEvent, ReleaseEvent
from sim.swarm import SimulatedSwarm, mavlink_sysid, sensor_rng
from sim.swarm_events import (
    JOIN_WAIT_S,
    RELEASE_GRACE_S,
    EventRecord,
    LinkGate,
    MissionEvents,
    StackNotice,
)


def mission_with(**kw):
    d = yaml.safe_load((MISSION_DIR / "hover_short.yaml").read_text())
    d.update(kw)
    return parse_mission(d)


def _mav(sysid=255):
    return M.MAVLink(None, srcSystem=sysid, srcComponent=190)


def heartbeat_bytes(mav) -> bytes:
    return mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)


def gripper_release_bytes(mav, target: int) -> bytes:
    return mav.command_long_encode(target, 1, M.MAV_CMD_DO_GRIPPER, 0, 1, M.GRIPPER_ACTION_RELEASE,
                                   0, 0, 0, 0, 0).pack(mav)


# --------------------------------------------------------------------------- the real swarm

def test_lockstep_build_ticks_and_seeds():
    m = mission_with(sensors={"mode": "geometric", "rate_hz": 25.0})
    with SimulatedSwarm.lockstep(m, seed=11) as a, SimulatedSwarm.lockstep(m, seed=11) as b, \
            SimulatedSwarm.lockstep(m, seed=12) as c:
        assert a.steps_per_tick == 10 and a.tick_s == pytest.approx(0.02) and a.sensor_every == 2
        assert a.seed == 11 and a.ports == []
        frames = []
        for sw in (a, b, c):
            ticks = []
            for _ in range(3):
                ticks.append(sw.begin_tick())
                sw.end_tick()
            assert [tk.frames is not None for tk in ticks] == [True, False, True]   # 25 Hz of 50 Hz ticks
            assert [tk.t_s for tk in ticks] == pytest.approx([0.0, 0.02, 0.04]) and sw.t_s == pytest.approx(0.06)
            frames.append(ticks[2].frames)
        assert len(frames[0]) == 3 and all(f.lidar is not None and f.tension is not None for f in frames[0])
        ten = [[f.tension.tension_n for f in fr] for fr in frames]
        pts = [np.concatenate([f.lidar.points_m.ravel() for f in fr]) for fr in frames]
        assert ten[0] == ten[1] and ten[0] != ten[2]                      # the sensor noise follows the seed
        assert np.array_equal(pts[0], pts[1]) and len(pts[0]) > 0 and not np.array_equal(pts[0], pts[2])
    # the sensors' stream is child 2 of the seed's SeedSequence (World draws children 0 and 1)
    assert sensor_rng(5).random() == np.random.default_rng(np.random.SeedSequence(5).spawn(3)[2]).random()
    assert mavlink_sysid(1) == 1 and mavlink_sysid(255) == 255 and mavlink_sysid(256) == 1


def test_raycast_sensors_get_the_world_bodies():
    with SimulatedSwarm.lockstep(mission_with(sensors={"mode": "raycast"})) as sw:
        frames = sw.begin_tick().frames
    assert [len(f.lidar.points_m) > 0 for f in frames] == [True] * 3     # the ring of neighbours hit by rays


def test_link_loss_cuts_both_directions_of_that_robot_only():
    m = mission_with(events=[{"type": "link_loss", "t_s": 0.1, "robot": 1, "duration_s": 0.2}])
    mav = _mav()
    with SimulatedSwarm.lockstep(m) as sw:
        pipes = sw.companion_transports()
        got = {1: [], 2: []}
        rx_before = None
        for _ in range(25):                          # 0 .. 0.48 s
            tk = sw.begin_tick()
            for k in (1, 2):
                got[k].append((tk.t_s, len(pipes[k - 1].read())))
                pipes[k - 1].write(heartbeat_bytes(mav))
            if tk.t_s == pytest.approx(0.1):
                rx_before = sw.status().link_stats[0].rx_messages
            if tk.t_s == pytest.approx(0.28):
                rx_during = sw.status().link_stats[0].rx_messages
            sw.end_tick()
        rx_after = sw.status().link_stats[0].rx_messages
        log = [(e.type, e.t_s, e.robot) for e in sw.event_log()]
    lost = [n for t, n in got[1] if 0.1 - 1e-9 <= t < 0.3 - 1e-9]
    assert lost and all(n == 0 for n in lost)                         # telemetry to the stack lost
    assert all(n > 0 for t, n in got[1] if t >= 0.3 - 1e-9) and all(n > 0 for t, n in got[1][1:5])
    assert all(n > 0 for _, n in got[2][1:])                          # robot 2 unaffected
    assert rx_during == rx_before and rx_after > rx_during            # the stack's bytes lost too
    assert log == [("link_loss", 0.1, 1), ("link_restored", 0.3, 1)]
    assert pipes[0].dropped_bytes > 0


def test_perception_dropout_leaves_only_the_load_cell():
    m = mission_with(events=[{"type": "perception_dropout", "t_s": 0.04, "robot": 2, "duration_s": 0.04}])
    with SimulatedSwarm.lockstep(m) as sw:
        seen = []
        for _ in range(6):
            tk = sw.begin_tick()
            seen.append((tk.t_s, [(f.lidar is None, f.payload is None, f.tension is None) for f in tk.frames]))
            sw.end_tick()
    for t, fl in seen:
        off = 0.04 - 1e-9 <= t < 0.08 - 1e-9
        assert fl[1] == (off, off, False), (t, fl)
        assert fl[0] == fl[2] == (False, False, False)


def test_gnss_glitch_is_the_estimators_gnss_fault_for_its_duration():
    m = mission_with(events=[{"type": "gnss_glitch", "t_s": 0.04, "robot": 2, "duration_s": 0.04}])
    with SimulatedSwarm.lockstep(m) as sw:
        seen = []
        for _ in range(6):
            tk = sw.begin_tick()
            seen.append((tk.t_s, list(sw.world.autopilot.est.gnss_fault)))
            sw.end_tick()
        log = [(e.type, e.robot) for e in sw.event_log() if e.type.startswith("gnss")]
    for t, fault in seen:
        on = 0.04 - 1e-9 <= t < 0.08 - 1e-9
        assert fault == [0, M.FAILURE_TYPE_WRONG if on else 0, 0], (t, fault)
    assert log == [("gnss_glitch", 2), ("gnss_restored", 2)]


def test_release_accepted_opens_over_mavlink_refused_opens_the_world_gripper():
    m = mission_with(events=[{"type": "release", "t_s": 0.0, "robot": 1}, {"type": "release", "t_s": 0.0, "robot": 2},
                             {"type": "motor_failure", "t_s": 0.02, "robot": 3, "motor": 2}])
    told = []

    def tell(notice: StackNotice) -> bool:
        told.append(notice)
        return notice.robot == 1

    mav = _mav()
    with SimulatedSwarm.lockstep(m) as sw:
        tk = sw.begin_tick(tell)
        assert list(tk.truth.attached) == [True, False, True]       # robot 2 refused: the world opened it
        sw.companion_transport(0).write(gripper_release_bytes(mav, target=1))   # what an accepting stack sends
        for _ in range(20):
            sw.end_tick()
            tk = sw.begin_tick(tell)
        assert not tk.truth.attached[0]
        assert sw.world.rotors.failed[2].tolist() == [False, True, False, False]
        log = [e.log_entry() for e in sw.event_log()]
    assert [(n.robot, n.t_s, type(n.event)) for n in told] == [(1, 0.0, ReleaseEvent), (2, 0.0, ReleaseEvent)]
    assert log[:3] == [{"t_s": 0.0, "type": "release", "robot": 1, "by": "flight stack (MAVLink gripper)"},
                       {"t_s": 0.0, "type": "release", "robot": 2, "by": "world gripper"},
                       {"t_s": 0.02, "type": "motor_failure", "robot": 3, "motor": 2}]
    grip = log[3]
    assert grip["type"] == "gripper_open" and grip["robot"] == 1 and grip["by"] == "MAVLink"
    assert 0.2 <= grip["t_s"] <= 0.26                                 # PD_GRIPPER_TO (0.2 s for the hook) after the command
    assert len(log) == 4                                              # opened in time: nothing forced


def test_sitl_build_binds_px4_ports_and_runs_one_autopilot_tick_first():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    base = 20000 + s.getsockname()[1] % 20000
    s.close()
    m = mission_with(sensors={"mode": "geometric", "rate_hz": 25.0})
    sw = SimulatedSwarm.sitl(m, base_port=base)
    try:
        assert [p.offboard_remote for p in sw.ports] == [base, base + 1, base + 2]
        assert sw.steps_per_tick == 2 and sw.t_s == pytest.approx(0.004)    # 250 Hz autopilot ticks, one done
        assert sw.sensor_every == 10                                          # 25 Hz
        with pytest.raises(RuntimeError, match="UDP"):
            sw.companion_transport(0)
        listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        listen.bind(("127.0.0.1", base))
        listen.settimeout(2.0)
        tk = sw.begin_tick()
        assert tk.frames is not None and len(tk.frames) == 3
        data = listen.recv(65535)
        listen.close()
        assert data[:1] == b"\xfd"                                            # MAVLink 2 telemetry of vehicle 1
    finally:
        sw.close()
    again = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    again.bind(("127.0.0.1", base + 40))                                      # close() released the sockets
    again.close()


# --------------------------------------------------------------------------- event rules on a stub world

class StubWorld:
    """attach_cable succeeds once `reach` is set; records what the events did."""

    def __init__(self, n=2):
        self.t_s, self.reach, self.calls = 0.0, False, []
        self.attached = np.ones(n, bool)

    def attach_cable(self, i):
        self.calls.append(("attach", i))
        if self.reach:
            self.attached[i] = True
        return self.reach

    def release_cable(self, i):
        self.calls.append(("release", i))
        self.attached[i] = False

    def cable_span_m(self, i):
        return 3.21

    def state(self):
        return types.SimpleNamespace(attached=self.attached.copy())

    def fail_motor(self, i, motor):
        self.calls.append(("fail", i, motor))


class _Pipe:
    def write(self, data):
        pass

    def read(self, max_bytes=None):
        return b""

    def close(self):
        pass


def _events(events, n=2):
    w = StubWorld(n)
    return MissionEvents(events, w, [LinkGate(_Pipe()) for _ in range(n)]), w


def test_join_waits_for_reach_then_hooks_or_gives_up():
    ev, w = _events([JoinEvent(type="join", t_s=1.0, robot=2)])
    told = []
    ev.update(0.98, told.append)
    assert told == [] and ev.log == []
    ev.update(1.0, lambda n: told.append(n) or True)
    assert [(n.robot, n.event.type) for n in told] == [(2, "join")]
    assert ev.log == [EventRecord(1.0, "join_waiting", 2, {"span_m": 3.21})]
    ev.update(5.0)
    w.reach = True
    ev.update(7.5)
    assert ev.log[-1] == EventRecord(7.5, "join", 2, {"waited_s": 6.5}) and len(ev.log) == 2
    ev2, _ = _events([JoinEvent(type="join", t_s=1.0, robot=1)])
    ev2.update(1.0)
    ev2.update(1.0 + JOIN_WAIT_S - 0.02)
    assert [e.type for e in ev2.log] == ["join_waiting"]
    ev2.update(1.0 + JOIN_WAIT_S)
    assert ev2.log[-1].log_entry() == {"t_s": 31.0, "type": "join_failed", "robot": 1,
                                       "reason": "cable does not reach the payload", "span_m": 3.21}


def test_accepted_release_is_forced_open_after_the_grace_time():
    ev, w = _events([ReleaseEvent(type="release", t_s=2.0, robot=1)])
    ev.update(2.0, lambda n: True)
    assert w.attached.tolist() == [True, True]              # the stack got it: nothing opened yet
    ev.update(2.0 + RELEASE_GRACE_S - 0.02)
    assert w.attached.tolist() == [True, True]
    ev.update(2.0 + RELEASE_GRACE_S)
    assert w.attached.tolist() == [False, True]
    assert [e.type for e in ev.log] == ["release", "gripper_forced"] and ev.log[1].t_s == 3.0
    ev.gripper(1, True)                                      # the endpoints' callback: logged with the world time
    assert ev.log[-1] == EventRecord(0.0, "gripper_open", 2, {"by": "MAVLink"}) and not w.attached[1]


def test_sitl_command_sources_name_each_vehicles_own_companion():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    base = 20000 + s.getsockname()[1] % 20000
    s.close()
    sw = SimulatedSwarm.sitl(mission_with(), base_port=base, command_sources=[(None, 191), (255, 190)])
    try:
        assert [sorted(ep.command_sources) for ep in sw.endpoints] == \
            [[(k, 191), (255, 190)] for k in (1, 2, 3)]
    finally:
        sw.close()
    sw = SimulatedSwarm.sitl(mission_with(), base_port=base)
    try:
        assert all(ep.command_sources is None for ep in sw.endpoints)        # default: anyone, as PX4
    finally:
        sw.close()


def test_no_attitude_or_position_telemetry_before_the_estimator_has_run():
    """t = 0: the bank has not run, so the vehicle sends heartbeats but no estimate (as PX4
    before its EKF initialises); one tick later the stack gets this tick's own position."""
    from pymavlink.dialects.v20 import common as M
    sw = SimulatedSwarm.lockstep(mission_with())
    try:
        parser = M.MAVLink(None)
        parser.robust_parsing = True

        def names():
            data = sw.companion_transport(0).read()
            return [m.get_type() for m in (parser.parse_buffer(data) or [])]
        sw.begin_tick()
        first = names()
        assert "HEARTBEAT" in first
        assert not {"LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "HIGHRES_IMU"} & set(first), first
        sw.end_tick()
        sw.begin_tick()
        second = names()
        assert "LOCAL_POSITION_NED" in second and "ATTITUDE" in second
    finally:
        sw.close()
