"""Closed-loop lockstep flights over modelled links (protocol/link_model.py): every real part
(World, autopilots, endpoints, pymavlink links, agents), the robots' MAVLink links lossy and late."""
from __future__ import annotations

import math

import pytest

from mission import MISSION_DIR
from mission.loader import parse_mission, read_yaml
from sim.swarm import SimulatedSwarm
from swarmlift.fly import fly, memory_link_agent


def binomial_ok(k: int, n: int, p: float, z: float = 3.5) -> bool:
    return abs(k / n - p) <= z * math.sqrt(p * (1 - p) / n)


def _fly(name: str, edit):
    data = read_yaml(MISSION_DIR / f"{name}.yaml")
    edit(data)
    m = parse_mission(data)
    made = {"swarm": None, "agents": []}

    def make_swarm(mission, seed, **kw):
        made["swarm"] = SimulatedSwarm.lockstep(mission, seed, **kw)
        return made["swarm"]

    def make_agent(mission, robot, transport):
        made["agents"].append(memory_link_agent(mission, robot, transport))
        return made["agents"][-1]
    return m, fly(m, None, make_swarm=make_swarm, make_agent=make_agent), made


def test_carry_survives_20_percent_loss_and_100_ms_latency():
    def edit(d):
        d["robots"]["defaults"]["link_model"] = {"loss": 0.2, "latency_s": 0.1}
    m, s, made = _fly("carry_short", edit)
    assert s["success"], s["failed_criteria"]
    assert s["delivered"] and s["delivery_error_m"] < 0.8       # 0.27 m flown (0.45 m before session 6; tolerance 1.0)
    assert s["tracking_error_m"]["p95"] < 0.8                  # 0.29 m flown (0.51 m before session 6)
    assert s["collisions"] == 0 and not s["payload_dropped"]
    for gate in made["swarm"].events.gates:            # the links really were that bad, both ways
        for ch in (gate.tx, gate.rx):
            assert ch.stats.sent > 1000 and binomial_ok(ch.stats.lost, ch.stats.sent, 0.2)
    reqs = [pc for ag in made["agents"] for pc in ag.link.stream_requests]
    assert sum(pc.attempts > 1 for pc in reqs) >= 5           # command retries carried them
    assert sum(pc.ok for pc in reqs) >= len(reqs) - 2
    for ag in made["agents"]:                                   # the measured round trip: 2 x 100 ms
        assert ag.link.round_trip_s() == pytest.approx(0.2, abs=0.03)


def test_degrade_event_latency_beyond_com_of_loss_t_trips_the_offboard_failsafe():
    """Robot 2's link gets 1.5 s of latency at 12 s: no setpoint reaches its vehicle for longer
    than COM_OF_LOSS_T (1 s), so the vehicle fails safe to HOLD as PX4 does; its stack sees the
    mode change (late, over the same link) and does not fight it; the others fly on."""
    def edit(d):
        d["events"] = [{"type": "link_degrade", "t_s": 12.0, "robot": 2, "duration_s": 4.0,
                        "link_model": {"latency_s": 1.5, "loss": 0.1}}]
    m, s, made = _fly("hover_short", edit)
    ev = [(e["type"], e["t_s"], e.get("robot")) for e in s["events"] if e["type"].startswith("link")]
    assert ev == [("link_degrade", 12.0, 2), ("link_restored", 16.0, 2)]
    notes = {k: ag.status.events for k, ag in enumerate(made["agents"], 1)}
    switched = [t for t, text in notes[2] if text.startswith("autopilot switched to")]
    com = made["swarm"].world.autopilot.commander
    # the vehicle: the last setpoint before 12 s + COM_OF_LOSS_T 1 s
    assert list(com.failsafe) == [False, True, False] and 12.9 < com.failsafe_t[1] < 13.1
    # the stack: the first 1 Hz HEARTBEAT with the new mode that the 10 % loss lets through
    # (this seed: the one sent at 15 s, 14 s was lost), 1.5 s late over the slow link
    assert len(switched) == 1 and com.failsafe_t[1] + 1.5 <= switched[0] <= com.failsafe_t[1] + 4.5, notes[2]
    assert switched[0] == pytest.approx(16.5)
    assert made["agents"][1].phase.value == "failsafe"
    assert all(not any(x.startswith("autopilot switched") for _, x in notes[k]) for k in (1, 3))
    g = made["swarm"].events.gates[1]
    assert g.params is None and g.rx.stats.lost > 0               # restored; the 10 % loss did bite
    assert s["max_payload_altitude_m"] >= 1.5 and s["collisions"] == 0
    # TIMESYNC measured the slow link all along: the round trip rose from one tick towards 1.5 s + 1 tick
    assert made["agents"][0].link.round_trip_s() == pytest.approx(0.02, abs=0.005)
    assert made["agents"][1].link.round_trip_s() > 0.5
