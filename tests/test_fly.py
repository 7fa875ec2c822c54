"""The lockstep runner's own logic (events, link loss, outputs, Ctrl-C, crashes, exit codes),
flown with small fake parts so each number below is known exactly. The real closed-loop
flights are in test_paper_missions.py."""
from __future__ import annotations

import json
import subprocess
import sys
import types
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from flightstack.phases import AgentStatus, Phase
from mission import MISSION_DIR
from mission.loader import parse_mission
from sim.mavlink.endpoint import EndpointStats
from sim.swarm import SimulatedSwarm
from sim.swarm_events import LinkGate, MissionEvents
from swarmlift.fly import agent_telemetry, fly
from swarmlift.report.rrd import read_scalars

ROOT = Path(__file__).resolve().parent.parent
G = 9.81


class FakeWorld:
    """Robots fly straight at 1 m/s to the targets their fake autopilots received; the payload
    hangs 1.6 m under the attached robots' mean and shares its weight equally."""

    def __init__(self, m):
        self.n, self.dt_s, self.t_s, self.m = m.robot_count, 1.0 / m.physics_rate_hz, 0.0, m
        self.pos = m.robot_start_positions().astype(float)
        self.target = self.pos.copy()
        self.attached = np.array([m.robot(k).attached for k in range(1, self.n + 1)])
        self.failed = np.zeros(self.n, bool)
        self.autopilot, self.collisions, self.collision_events, self.closed = None, 0, [], False

    def step(self, k=1):
        dt = k * self.dt_s
        d = self.target - self.pos
        d[self.failed] = [0, 0, -100]
        dist = np.linalg.norm(d, axis=1, keepdims=True)
        self.pos += d * np.minimum(1.0, 1.0 * dt / np.maximum(dist, 1e-9))
        self.pos[:, 2] = np.maximum(self.pos[:, 2], 0.0)
        self.t_s = round(self.t_s + dt, 9)

    def state(self):
        att = self.attached.copy()
        pay = self.pos[att].mean(axis=0) - [0, 0, 1.6] if att.any() else np.array([0, 0, 0.075])
        pay[2] = max(pay[2], 0.075)
        hanging = pay[2] > 0.1
        ten = np.where(att & hanging, self.m.payload.mass_kg * G / max(att.sum(), 1), 0.0)
        return types.SimpleNamespace(
            t_s=self.t_s, robot_pos_m=self.pos.copy(), robot_vel_m_s=np.zeros((self.n, 3)),
            robot_quat_xyzw=np.tile([0, 0, 0, 1.0], (self.n, 1)), payload_pos_m=pay, payload_vel_m_s=np.zeros(3),
            attached=att, tension_n=ten, wind_m_s=np.zeros((self.n, 3)), thrust_saturated=None)

    def release_cable(self, i):
        self.attached[i] = False

    def attach_cable(self, i):
        self.attached[i] = True
        return True

    def fail_motor(self, i, motor=None):
        self.failed[i] = True

    def close(self):
        self.closed = True


class FakeEndpoint:
    """Reads 'T x y z' (target) and 'G' (gripper) lines, sends 'P x y z' telemetry."""

    def __init__(self, i, tr, gripper, world):
        self.i, self.tr, self.gripper, self.world, self.rx = i, tr, gripper, world, 0
        self.stats = EndpointStats()

    def update(self, t):
        for line in self.tr.read().decode().splitlines():
            self.rx += 1
            if line.startswith("T"):
                self.world.target[self.i] = [float(v) for v in line.split()[1:]]
            elif line == "G":
                self.gripper(self.i, True)
        p = self.world.pos[self.i]
        self.tr.write(f"P {p[0]} {p[1]} {p[2]}\n".encode())

    def close(self):
        self.tr.close()


class FakeAgent:
    """Climbs to the first lift goal's altitude + 1.6 m; on a release event opens its gripper."""

    def __init__(self, m, k, link, crash_at=None, interrupt_at=None):
        self.k, self.link, self.rx_times, self.frames = k, link, [], []
        self.alt = next((g.altitude_m for g in m.goals if g.type == "lift"), 2.0) + 1.6
        self.start = m.robot_start_positions()[k - 1]
        self.crash_at, self.interrupt_at, self.to_release = crash_at, interrupt_at, False
        self.status = AgentStatus(robot=k, attached=True, phase=Phase.TRANSPORT)
        self.closed = False

    def on_sensors(self, frame):
        self.frames.append(frame)

    def on_event(self, ev):
        if ev.type == "release":
            self.to_release = True
            return True
        return False

    def step(self, now):
        if self.crash_at is not None and now >= self.crash_at:
            raise RuntimeError("agent bug")
        if self.interrupt_at is not None and now >= self.interrupt_at:
            raise KeyboardInterrupt
        if self.link.read():
            self.rx_times.append(now)
        tgt = [self.start[0], self.start[1], self.alt]
        self.link.write(f"T {tgt[0]} {tgt[1]} {tgt[2]}\n".encode())
        if self.to_release:
            self.link.write(b"G\n")
            self.to_release = False
        self.status.position_ref_m = np.array(tgt)
        self.status.virtual_node_m = np.array([tgt[0], tgt[1], tgt[2] + 1.0])
        self.status.payload_ref_m = np.array([0.0, 0.0, self.alt - 1.6 + 0.1])   # 0.1 m above where it hangs

    def close(self):
        self.closed = True


class FakeSuite:
    def __init__(self, m):
        self.n = m.robot_count

    def sample(self, state, estimates):
        from protocol.messages import (
            LidarScan,
            PayloadDetection,
            SensorFrame,
            TensionReading,
        )
        return [SensorFrame(state.t_s, LidarScan(state.t_s), PayloadDetection(state.t_s, True),
                            TensionReading(state.t_s, float(state.tension_n[i]))) for i in range(self.n)]


class _End:
    """One end of a fake byte pipe."""

    def __init__(self, rx, tx):
        self.rx, self.tx = rx, tx

    def write(self, d):
        self.tx.append(d)

    def read(self, max_bytes=None):
        out = b"".join(self.rx)
        self.rx.clear()
        return out

    def close(self):
        pass


def fake_parts(**agent_kw):
    """(make_swarm, make_agent, made): a SimulatedSwarm of the fakes above (10 Hz sensor frames,
    the real mission events and link gates) and fake agents on its pipes."""
    made = {}

    def make_swarm(m, seed, gui=False):
        w = made["world"] = FakeWorld(m)
        pipes = []
        for _ in range(m.robot_count):
            a, b = deque(), deque()
            pipes.append((_End(a, b), _End(b, a)))
        gates = [LinkGate(companion) for _, companion in pipes]
        events = MissionEvents(m.events, w, gates)
        made["endpoints"] = [FakeEndpoint(i, vehicle, events.gripper, w) for i, (vehicle, _) in enumerate(pipes)]
        ctrl_hz = m.controller.control_rate_hz
        return SimulatedSwarm(m, w, made["endpoints"], events, FakeSuite(m), seed=seed,
                              steps_per_tick=round(m.physics_rate_hz / ctrl_hz), sensor_every=round(ctrl_hz / 10.0),
                              companions=gates, endpoint_update=lambda eps, t: [ep.update(t) for ep in eps])

    def make_agent(m, k, transport):
        a = FakeAgent(m, k, transport, **agent_kw)
        made.setdefault("agents", []).append(a)
        return a

    return make_swarm, make_agent, made


def _fly(m, out=None, **agent_kw):
    make_swarm, make_agent, made = fake_parts(**agent_kw)
    return fly(m, out, make_swarm=make_swarm, make_agent=make_agent), made


def mission_with(**kw):
    import yaml
    d = yaml.safe_load((MISSION_DIR / "hover_short.yaml").read_text())
    d.update(kw)
    return parse_mission(d)


def test_flight_outputs_and_numbers(tmp_path):
    m = mission_with(duration_s=8.0, controller={"transport_start_s": 5.0})   # the lift starts inside the flight
    s, made = _fly(m, tmp_path / "run")
    out = Path(s["out_dir"])
    assert out == tmp_path / "run" and not list(tmp_path.glob(".run.partial*"))
    assert {"summary.json", "timeseries.csv", "telemetry.rrd", "tension_violin.png", "mission.json"} <= \
        {p.name for p in out.iterdir()}
    disk = json.loads((out / "summary.json").read_text())
    assert disk["success"] is True and disk["interrupted"] is False
    assert s["sim_time_s"] == pytest.approx(8.0)
    assert s["tension_n"]["1"]["mean"] == pytest.approx(1.5 * G / 3, rel=1e-6)
    assert s["tension_balance"] == pytest.approx(1.0)
    assert s["tracking_error_m"]["median"] == pytest.approx(0.1, abs=1e-6)   # after the climb
    assert made["world"].closed and all(a.closed for a in made["agents"])
    t, ten = read_scalars(out / "telemetry.rrd", "plots/tension")
    assert len(t) == s["samples"] and np.diff(t)[:-1] == pytest.approx(3 / 50.0)   # every 3rd 50 Hz tick (+ the last)


def test_release_goes_through_the_stack_and_the_others_take_the_load():
    m = mission_with(duration_s=10.0, events=[{"type": "release", "t_s": 6.0, "robot": 2}])
    s, made = _fly(m)
    w = made["world"]
    assert [e["type"] for e in s["events"]] == ["release", "gripper_open"]
    assert list(w.attached) == [True, False, True]
    assert w.state().tension_n == pytest.approx([1.5 * G / 2, 0.0, 1.5 * G / 2])


def test_event_log_and_link_loss(tmp_path):
    m = mission_with(duration_s=10.0, events=[
        {"type": "release", "t_s": 6.0, "robot": 2},
        {"type": "link_loss", "t_s": 2.0, "robot": 1, "duration_s": 3.0},
        {"type": "perception_dropout", "t_s": 1.0, "robot": 3, "duration_s": 2.0},
        {"type": "motor_failure", "t_s": 8.0, "robot": 3}])
    s, made = _fly(m)
    ev = [(e["type"], e["t_s"], e.get("robot")) for e in s["events"]]
    assert ("link_loss", 2.0, 1) in ev and ("link_restored", 5.0, 1) in ev
    assert ("perception_dropout", 1.0, 3) in ev and ("perception_restored", 3.0, 3) in ev
    assert ("release", 6.0, 2) in ev and ("motor_failure", 8.0, 3) in ev
    grip = [e for e in s["events"] if e["type"] == "gripper_open"]
    assert grip and grip[0]["robot"] == 2 and 6.0 < grip[0]["t_s"] <= 6.1 and grip[0]["by"] == "MAVLink"
    rx = np.array(made["agents"][0].rx_times)
    assert not np.any((rx > 2.0 + 1e-6) & (rx < 5.0 - 1e-6))        # nothing arrived during the loss
    assert np.any(rx >= 5.0) and np.any(rx < 2.0)
    fr = made["agents"][2].frames
    off = [f for f in fr if 1.0 < f.t_s < 3.0]
    assert off and all(f.lidar is None and f.payload is None and f.tension is not None for f in off)
    assert all(f.lidar is not None for f in fr if f.t_s > 3.1)
    assert made["world"].pos[2, 2] < 2.0                               # robot 3 fell after its motor failure


def test_ctrl_c_keeps_a_readable_report(tmp_path):
    m = mission_with(duration_s=10.0)
    s, made = _fly(m, tmp_path / "run", interrupt_at=3.0)
    assert s["interrupted"] and not s["success"] and "interrupted" in s["failed_criteria"]
    assert s["sim_time_s"] == pytest.approx(3.0, abs=0.05)
    disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert disk["interrupted"] is True
    t, _ = read_scalars(tmp_path / "run" / "telemetry.rrd", "plots/tension")
    assert t[-1] == pytest.approx(3.0, abs=0.06)


def test_crash_mid_flight_is_reported_with_data(tmp_path):
    s, made = _fly(mission_with(duration_s=10.0), tmp_path / "run", crash_at=2.0)
    assert s["error"] == "RuntimeError: agent bug" and not s["success"]
    assert made["world"].closed and all(a.closed for a in made["agents"])
    assert (tmp_path / "run" / "timeseries.csv").stat().st_size > 1000


def test_existing_output_is_refused(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "x").write_text("keep")
    with pytest.raises(FileExistsError):
        _fly(mission_with(duration_s=1.0, controller={"transport_start_s": 0.5}), tmp_path / "run")
    assert (tmp_path / "run" / "x").read_text() == "keep"


def test_agent_telemetry_reads_the_typed_status():
    a, b = types.SimpleNamespace(status=AgentStatus(robot=1, attached=True)), types.SimpleNamespace(status=AgentStatus(robot=2, attached=True))
    a.status.phase, a.status.virtual_node_m = Phase.HOLD_CLEAR, np.array([1.0, 2, 3])
    b.status.position_ref_m, b.status.payload_ref_m = np.array([4.0, 5, 6]), np.array([7.0, 8, 9])
    tel = agent_telemetry([a, b])
    assert tel.mode == ["hold_clear", "init"]
    assert tel.node_m[0].tolist() == [1, 2, 3] and np.isnan(tel.node_m[1]).all()
    assert np.isnan(tel.ref_m[0]).all() and tel.ref_m[1].tolist() == [4, 5, 6]
    assert np.isnan(tel.payload_ref_m[0]).all() and tel.payload_ref_m[1].tolist() == [7, 8, 9]
    a.status.neighbours_seen = 3
    assert agent_telemetry([a, b]).neighbours_seen.tolist() == [3, 0]


def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "swarmlift.cli", "fly", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nframe: ENU\npayload: {mass_kg: 1}\nrobots:\n  list: [{cable_length_m: -1}]\n")
    out = tmp_path / "out"
    r = _cli(str(bad), "--out", str(out))
    assert r.returncode == 2 and "robots.list[0].cable_length_m: must be > 0, got -1" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists() and not list(tmp_path.glob(".out*"))
    r = _cli(str(tmp_path / "missing.yaml"), "--out", str(out))
    assert r.returncode == 2 and "no such mission file" in r.stderr and not out.exists()
    r = _cli("hover_short", "--duration", "-1", "--out", str(out))
    assert r.returncode == 2 and "--duration: must be > 0" in r.stderr and not out.exists()
