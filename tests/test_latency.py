"""The stack's own state across a slow link (flightstack/latency.py, AutopilotLink.state_age_s):
sample ages from the messages' own time stamps, the disturbance observer, and a hover over a
radio with 100 ms latency and 10 % loss."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.latency import VEHICLE_RESPONSE_S, DelayPredictor
from mission import MISSION_DIR
from mission.loader import parse_mission, read_yaml

PERIOD = 0.02


def _vehicle_run(disturbance, up_ticks=5, down_ticks=5, seconds=3.0, lose_every=7):
    """A point mass flying the acceleration setpoints it receives plus `disturbance`, its state
    sampled every tick and seen by the predictor `down_ticks` later (every `lose_every`-th sample
    lost), its setpoints reaching it `up_ticks` after they are sent and its acceleration
    following them VEHICLE_RESPONSE_S later; the stack sends a sinusoid."""
    lag = round(VEHICLE_RESPONSE_S / PERIOD)
    d = np.asarray(disturbance, float)
    pred = DelayPredictor(PERIOD, disturbance_gain=1.0)
    p, v = np.zeros(3), np.zeros(3)
    truth, inflight, seen = [], [], None
    applied = np.zeros(3)
    errs = []
    rtt = (up_ticks + down_ticks) * PERIOD
    for k in range(int(seconds / PERIOD)):
        t = k * PERIOD
        truth.append((t, p.copy(), v.copy()))
        if k >= down_ticks and (k - down_ticks) % lose_every:
            seen = truth[k - down_ticks]
        if seen is not None:
            pred.observe(t, t - seen[0], seen[2], rtt)
            h = pred.horizon_s(rtt)
            pp, vp = pred.predict(t, h, seen[1], seen[2])
            if k > 2 * (up_ticks + down_ticks) + 75:
                # the state when a setpoint sent now acts, less the designed one period
                j = k + up_ticks - 1
                errs.append((j, pp, vp))
        a = np.array([0.5 * math.sin(2.0 * t), 0.3 * math.cos(1.3 * t), 0.0]) - d
        pred.sent(t, a)
        inflight.append((k + up_ticks + lag, a))
        while inflight and inflight[0][0] <= k + 1:
            applied = inflight.pop(0)[1]
        acc = applied + d
        p = p + v * PERIOD + 0.5 * acc * PERIOD ** 2
        v = v + acc * PERIOD
    return pred, truth, errs


def _worst(truth, errs):
    n = len(truth)
    pe = [np.linalg.norm(pp - truth[j][1]) for j, pp, _ in errs if j < n]
    ve = [np.linalg.norm(vp - truth[j][2]) for j, _, vp in errs if j < n]
    return max(pe), max(ve)


def test_disturbance_observer_learns_the_cable_pull_and_the_prediction_holds_it():
    """A robot compensating a 2.2 m/s^2 cable pull (its setpoints point away from the pull):
    predicting with the setpoints alone is off by the pull times the horizon; with the
    observer the prediction is within 5 mm and 3 cm/s of the state when the setpoint acts."""
    pull = [-2.2, 1.0, 0.0]
    pred, truth, errs = _vehicle_run(pull)
    assert pred.disturbance_m_s2 == pytest.approx(pull, abs=0.05)
    pos_err, vel_err = _worst(truth, errs)
    assert pos_err < 0.005 and vel_err < 0.03, (pos_err, vel_err)
    # the same run with the observer's estimate withheld: 10x worse in velocity
    blind = DelayPredictor(PERIOD, disturbance_gain=1.0)
    blind.observe = lambda *a, **k: None                 # no stamps: round trip only, no disturbance
    t, p0, v0 = truth[-20]
    for ts, a in pred._sent:
        blind.sent(ts, a)
    pb, vb = blind.predict(truth[-1][0], 0.18, p0, v0)
    pw, vw = pred.predict(truth[-1][0], 0.18, p0, v0)
    assert np.linalg.norm(vb - vw) > 0.35                # 2.4 m/s^2 x 0.18 s


def test_a_lost_sample_is_predicted_one_tick_further():
    """The horizon is the round trip's excess plus how late this tick's sample is: the tick
    after a lost sample predicts 20 ms further, and the prediction still matches the truth."""
    pred, truth, errs = _vehicle_run([0.0, 0.0, 0.0], lose_every=3)
    assert pred.arrival_age_s == pytest.approx(5 * PERIOD, abs=1e-9)
    one = DelayPredictor(PERIOD)
    one.observe(1.0, 0.1, np.zeros(3), 0.2)                    # sampled at 0.9 s
    assert one.horizon_s(0.2) == pytest.approx(0.2 - PERIOD)
    one.observe(1.0 + PERIOD, 0.1 + PERIOD, np.zeros(3), 0.2)  # no newer sample this tick
    assert one.horizon_s(0.2) == pytest.approx(0.2)
    pos_err, vel_err = _worst(truth, errs)
    assert pos_err < 0.002 and vel_err < 0.01, (pos_err, vel_err)


def test_perfect_link_passes_the_state_unchanged():
    pred = DelayPredictor(PERIOD)
    pred.observe(1.0, 0.01, np.ones(3), PERIOD)
    assert pred.horizon_s(PERIOD) == 0.0 and pred.horizon_s(math.nan) == 0.0
    pos = np.array([1.0, 2.0, 3.0])
    assert pred.predict(1.0, 0.0, pos, np.ones(3))[0] is pos


def _hover(link_model: dict, seconds: float = 16.0):
    """hover_short (3 robots, 1.5 kg at 2 m from 9 s) over the given link; per tick: each
    stack's state-age estimate, the true age of its sample (vehicle clock = sim clock in
    lockstep) and the robot's distance from its design slot."""
    from sim.swarm import SimulatedSwarm
    from swarmlift.fly import memory_link_agent
    d = read_yaml(MISSION_DIR / "hover_short.yaml")
    d["robots"]["defaults"]["link_model"] = link_model
    m = parse_mission(d)
    swarm = SimulatedSwarm.lockstep(m, m.seed)
    agents = [memory_link_agent(m, k, swarm.companion_transport(k - 1)) for k in range(1, 4)]
    est, true, slot_err = [], [], []
    try:
        for _ in range(int(seconds / PERIOD)):
            tk = swarm.begin_tick(lambda n: bool(agents[n.robot - 1].on_event(n.event)))
            if tk.frames is not None:
                for ag, fr in zip(agents, tk.frames):
                    ag.on_sensors(fr)
            for i, ag in enumerate(agents):
                ag.step(tk.t_s)
                ms = ag.link.telemetry.position_time_boot_ms
                if ms >= 0:
                    est.append(ag.link.state_age_s(tk.t_s))
                    true.append(tk.t_s - ms * 1e-3)
                ref = ag.status.position_ref_m
                if tk.t_s > 11.0 and ref is not None:
                    slot_err.append(float(np.linalg.norm(tk.truth.robot_pos_m[i] - ref)))
            swarm.end_tick()
        collisions = swarm.status().collisions
    finally:
        for ag in agents:
            ag.close()
        swarm.close()
    return np.array(est), np.array(true), np.array(slot_err), collisions


def test_hover_with_100_ms_latency_and_10_percent_loss():
    """The stack knows how old its own state is from the stamps (within the 20 ms tick that
    quantizes the lockstep clock: the TIMESYNC offset's error), and the formation holds its
    slots over the bad radio. Slot error p95 / max with the autopilot model's PX4 hover-thrust
    estimator (which learns the 1.5 kg lift at PX4's ~8 s pace, so the lift sags as on PX4):
    perfect link 0.27 / 0.29 m, this link 0.48 / 0.52 m, this link without the predictor
    (horizon 0) 8.6 / 9.4 m and 5 contacts (the old, fast estimator: 0.28 / 0.31 m with it,
    0.50 / 0.55 m before session 6's predictor)."""
    est, true, slot_err, collisions = _hover({"loss": 0.1, "latency_s": 0.1, "jitter_s": 0.01})
    ok = np.isfinite(est)
    assert ok.mean() > 0.9                                # stamped from the first TIMESYNC on
    assert np.max(np.abs(est[ok] - true[ok])) <= 0.0201
    assert np.median(true[ok]) == pytest.approx(0.12, abs=0.021)  # 100 ms + jitter, on the 20 ms grid
    assert np.percentile(slot_err, 95) < 0.55 and slot_err.max() < 0.6, (np.percentile(slot_err, 95), slot_err.max())
    assert collisions == 0
