"""One robot, one process: `swarmlift sitl` and three `swarmlift agent` processes carry a payload.

The simulator process (`swarmlift sitl mission/sitl_three_robots.yaml`) runs the world in real
time behind PX4 SITL's UDP ports (base port moved off 14540 so other tests and a local QGC do not
collide); each robot's flight stack is its own OS process that knows only the mission file, its
robot number, its autopilot link URL (udpin://127.0.0.1:B+i) and its sensor port (B+1000+i).
Nothing else is shared: no ground truth reaches the agents. The outcome is read from the
simulator's `--summary` JSON (ground truth, written when sitl stops at --duration).
"""
from __future__ import annotations

import json
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "mission" / "sitl_three_robots.yaml"
N = 3
SIM_S = 24.0                 # simulated seconds sitl runs (q_0(t) ends at ~21.5 s mission time)
WALL_LIMIT_S = 170.0         # hard stop for the whole flight (a loaded 2-core machine)
TOL_M = 0.5                  # = the mission's success.delivery_tolerance_m


def _sensor_rate_hz() -> float:
    """The mission's sensors.rate_hz (what lockstep `swarmlift fly` hands the stacks)."""
    from mission.loader import load_mission
    m = load_mission(MISSION)
    return float(m.sensors.rate_hz or m.controller.control_rate_hz)


def _ports(base: int) -> list[int]:
    """Every UDP port the plan uses (sim/mavlink/transport.px4_sitl_ports + sensors)."""
    out = [base + 10]
    for i in range(N):
        out += [base + i, base + 40 + i, base + 4030 + i, base + 1000 + i]
    return out


def _free_base() -> int:
    rnd = random.Random(os.getpid() ^ int(time.time()))
    for _ in range(50):
        base = rnd.randrange(20000, 40000, 50)
        socks = []
        try:
            for p in _ports(base):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP port block")


class Proc:
    """A child process whose stdout+stderr lines are collected by a thread."""

    def __init__(self, name: str, args: list[str]):
        self.name, self.lines = name, []
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.p = subprocess.Popen([sys.executable, "-m", "swarmlift.cli", *args], cwd=ROOT, env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.t = threading.Thread(target=self._read, daemon=True)
        self.t.start()

    def _read(self):
        for line in self.p.stdout:
            self.lines.append(line.rstrip())

    def has(self, text: str) -> bool:
        return any(text in line for line in list(self.lines))

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
            try:
                self.p.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5.0)
        self.t.join(2.0)

    def tail(self, n: int = 15) -> str:
        return f"--- {self.name} (rc {self.p.poll()}) ---\n" + "\n".join(self.lines[-n:])


def _wait(cond, timeout_s: float, what: str, procs) -> None:
    t_end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out waiting for {what}\n" + "\n".join(p.tail() for p in procs))
        time.sleep(0.1)


@pytest.mark.timeout(300)
def test_three_agent_processes_carry_the_payload_against_a_sitl_process(tmp_path):
    base = _free_base()
    summary_path = tmp_path / "sitl_summary.json"
    agents, sitl = [], None
    try:
        for k in range(1, N + 1):
            agents.append(Proc(f"agent {k}", [
                "agent", "--mission", str(MISSION), "--robot", str(k),
                "--connect", f"udpin://127.0.0.1:{base + k - 1}",
                "--sensors", f"udpin://127.0.0.1:{base + 1000 + k - 1}",
                "--duration", str(WALL_LIMIT_S), "--status-every", "0.5"]))
        # agents first: their sockets are bound and they wait in INIT before simulated time starts
        _wait(lambda: all(a.has(f"robot {a.name[-1]} ") for a in agents), 60.0, "agents up", agents)
        sitl = Proc("sitl", ["sitl", str(MISSION), "--base-port", str(base), "--duration", str(SIM_S),
                             "--sensor-rate", str(_sensor_rate_hz()), "--status-every", "5",
                             "--summary", str(summary_path)])
        procs = [sitl, *agents]
        _wait(lambda: sitl.has("ready"), 60.0, "sitl ready", procs)
        try:
            sitl.p.wait(WALL_LIMIT_S)
        except subprocess.TimeoutExpired:
            raise AssertionError("sitl did not reach --duration in time\n" + "\n".join(p.tail() for p in procs))
        sitl.t.join(2.0)
        # every agent flew the whole carry in OFFBOARD, in its own process
        for a in agents:
            assert a.p.poll() is None, a.tail()
            assert a.has("transport") and a.has("OFFBOARD"), a.tail()
            assert not a.has("failsafe"), a.tail()         # PX4 never left OFFBOARD on its own
        assert sitl.p.returncode == 0, sitl.tail(30)
        s = json.loads(summary_path.read_text())
    finally:
        for p in agents + ([sitl] if sitl else []):
            p.stop()
    # pytest -s: the measured figures, and how often an agent's status line showed LINK_LOST
    # (no autopilot HEARTBEAT for 3 wall seconds: heartbeats are 1 Hz of *simulated* time)
    print(json.dumps(s))
    print("status lines in link_lost:", [sum("link_lost" in x for x in a.lines) for a in agents])
    assert s["sim_time_s"] == pytest.approx(SIM_S, abs=0.05)
    assert s["sensor_frames_sent"] == pytest.approx(N * SIM_S * _sensor_rate_hz(), rel=0.02)
    assert s["delivery_target_m"] == pytest.approx([3.0, 0.0, 0.075], abs=1e-6)
    # lifted (lift goal 1.5 m) and carried 3 m east, set down within the tolerance, at rest
    assert s["max_payload_altitude_m"] > 1.2
    assert s["delivery_error_m"] < TOL_M, s["final_payload_m"]
    assert s["final_payload_m"][0] > 2.5
    assert s["final_payload_speed_m_s"] < 0.3
    assert s["collisions"] == 0, s["collision_events"]
    assert all(s["attached"]) and all(s["armed"])
    # every robot was flown through its own MAVLink link: setpoints streamed, none refused, no junk
    assert all(n > 500 for n in s["setpoints_accepted"]), s["setpoints_accepted"]
    assert s["setpoints_rejected"] == [0, 0, 0] and s["rx_bad_frames"] == [0, 0, 0]
    # the robots still hover above the resting payload (none landed on it or dropped)
    assert all(z > 0.8 for _, _, z in s["robot_pos_m"]), s["robot_pos_m"]
