"""Golden trajectories of the trackers: NeighbourTracker, PayloadTracker, CableForceEstimator and
the Perception facade over scripted inputs (neighbours entering and leaving range, crossing
tracks and the assignment fallback, clutter, corrupt returns, dropouts, camera misses and false
detections, cable release), compared with outputs recorded in tests/golden/*.json.

The fixtures were recorded before the trackers lost their stepwise/filterpy backends (the
port-time reference); the compiled trackers must reproduce them to 1e-9 (a pure refactor keeps
the bits; a changed gate, timeout or filter equation moves them by millimetres or more).
Re-record only for an intended behaviour change, and say so in the commit:

    PYTHONPATH=. python tests/test_perception_golden.py --record [fixture ...]
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from flightstack.perception import Perception
from flightstack.perception.neighbours import NeighbourTracker
from flightstack.perception.payload import PayloadTracker
from flightstack.perception.tension import CableForceEstimator
from protocol.messages import LidarScan, PayloadDetection, TensionReading

GOLDEN_DIR = Path(__file__).parent / "golden"
ATOL = 1e-9
EVERY = 5            # numbers of every 5th frame are stored (ids and counts of every frame)


def rounded(v):
    """Floats to 12 significant digits (fixture size), recursively; NaN stays NaN."""
    if isinstance(v, float):
        return v if not math.isfinite(v) else float(f"{v:.12g}")
    if isinstance(v, (list, tuple)):
        return [rounded(x) for x in v]
    if isinstance(v, dict):
        return {k: rounded(x) for k, x in v.items()}
    return v


def save(name: str, data) -> None:
    GOLDEN_DIR.mkdir(exist_ok=True)
    (GOLDEN_DIR / f"{name}.json").write_text(json.dumps(rounded(data), separators=(",", ":")) + "\n")


def load(name: str):
    return json.loads((GOLDEN_DIR / f"{name}.json").read_text())


def assert_matches(got, want, path="") -> None:
    """Same structure; floats within ATOL (NaN matches NaN), everything else equal."""
    if isinstance(want, float) or isinstance(got, float):
        assert isinstance(got, (int, float)) and isinstance(want, (int, float)), path
        if math.isnan(want):
            assert math.isnan(got), path
        else:
            assert abs(got - want) <= ATOL, f"{path}: {got!r} != {want!r}"
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{path}: length {len(got)} != {len(want)}"
        for k, (a, b) in enumerate(zip(got, want)):
            assert_matches(a, b, f"{path}[{k}]")
    elif isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), path
        for k in want:
            assert_matches(got[k], want[k], f"{path}.{k}")
    else:
        assert got == want, f"{path}: {got!r} != {want!r}"


# -- scripted inputs -------------------------------------------------------------------------------
def reflector_returns(rel: np.ndarray, rng: np.random.Generator, k: int = 6, radius: float = 0.2,
                      noise: float = 0.03) -> np.ndarray:
    """k returns on the near half of a sphere at rel (relative to the sensor), with noise."""
    d = rng.normal(size=(k, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    u = rel / np.linalg.norm(rel)
    d[d @ u > 0] *= -1
    return rel + radius * d + rng.normal(0, noise, (k, 3))


def enter_leave_scans(seed: int = 1, steps: int = 300):
    """Observer drifting east at 10 m; a neighbour flying in from 9 m to 2 m and out again
    (range 6 m); one hovering 3 m away; one that vanishes for 0.8 s (> the 0.5 s timeout: the
    track goes, a new id comes back); 3 cm range noise, 5 % per-target dropout."""
    rng = np.random.default_rng(seed)
    for k in range(steps):
        t = 0.02 * k
        own = np.array([0.2 * t, 0.0, 10.0])
        tgt = [np.array([9.0 - 7.0 * math.sin(math.pi * t / 6.0), 1.0, 10.2]),
               np.array([0.0, 3.0, 10.0]),
               np.array([-2.0, -2.0 + 0.3 * t, 10.5])]
        pts = [reflector_returns(p - own, rng) for j, p in enumerate(tgt)
               if rng.random() >= 0.05 and not (j == 2 and 2.0 <= t < 2.8)]
        meas_own = own + rng.normal(0, 0.02, 3)
        yield LidarScan(t, np.concatenate(pts) if pts else np.zeros((0, 3)), 6.0), meas_own, t


def clutter_scans(seed: int, steps: int = 400):
    """5 neighbours, two crossing 0.15 m apart (their clusters merge, their tracks collide: the
    assignment fallback and duplicate merges), spurious single returns, NaN/inf returns, missing
    scans, a NaN own position now and then, repeated and backward time stamps."""
    rng = np.random.default_rng(seed)
    t = 0.0
    for k in range(steps):
        t += 0.02 if k % 97 else -0.01
        if k % 131 == 5:
            t -= 0.02
        own = np.array([0.1 * np.sin(t), 0.0, 10.0]) + rng.normal(0, 0.01, 3)
        tgt = np.array([[3.0, 0.0, 10.0], [-2.0 + 0.8 * t, 2.0, 10.0], [2.0 - 0.8 * t, 2.15, 10.0],
                        [0.0, -4.0 + 0.2 * np.cos(3 * t), 10.5], [6.0, 6.0, 10.0]])
        pts = []
        for j, p in enumerate(tgt):
            if rng.random() < 0.1 or (j == 4 and 3.0 < t < 4.0):
                continue
            pts.append(p - own + rng.normal(0, 0.05, (6, 3)))
        if rng.random() < 0.2:
            pts.append(rng.uniform(-5, 5, (1, 3)))
        pts = np.concatenate(pts) if pts else np.zeros((0, 3))
        if rng.random() < 0.03:
            pts[0, int(rng.integers(0, 3))] = np.nan if rng.random() < 0.5 else np.inf
        if rng.random() < 0.02:
            own = own.copy()
            own[1] = np.nan
        yield (None if rng.random() < 0.05 else LidarScan(t, pts)), own, t


def big_scans(seed: int = 3, steps: int = 4):
    """A 20 x 20 grid of neighbours 1.5 m apart (2400 returns per scan: more than any 10-robot
    flight, exercising the large-scan case)."""
    rng = np.random.default_rng(seed)
    g = np.array([(i, j) for i in range(20) for j in range(20)], dtype=float) * 1.5 - 14.25
    for k in range(steps):
        t = 0.02 * k
        rel = np.c_[g + 0.1 * t, np.full(len(g), 0.5)]
        pts = np.concatenate([reflector_returns(r, rng, noise=0.01) for r in rel])
        yield LidarScan(t, pts, 50.0), np.array([0.0, 0.0, 10.0]), t


def neighbour_record(tracker: NeighbourTracker, inputs, every: int = EVERY, changes=None) -> dict:
    """Per frame the reported track ids; every `every` frames their [position, velocity, age]."""
    ids, num = [], []
    for k, (scan, own, t) in enumerate(inputs):
        if changes and k in changes:
            for name, value in changes[k].items():
                setattr(tracker, name, value)
        out = tracker.update(scan, own, t_s=t)
        ids.append([n.track_id for n in out])
        if k % every == 0:
            num.append([list(map(float, n.position_m)) + list(map(float, n.velocity_m_s)) + [float(n.age_s)]
                        for n in out])
    return {"ids": ids, "numbers": num, "n_tracks": tracker.n_tracks}


def big_record(tracker: NeighbourTracker, inputs) -> dict:
    """The grid scenario: ids per frame, and per frame the sum and first 3 reported states."""
    ids, summary = [], []
    for scan, own, t in inputs:
        out = tracker.update(scan, own, t_s=t)
        ids.append([n.track_id for n in out])
        x = np.array([np.r_[n.position_m, n.velocity_m_s] for n in out]).reshape(-1, 6)
        summary.append({"sum": x.sum(axis=0).tolist(), "first": x[:3].tolist()})
    return {"ids": ids, "summary": summary, "n_tracks": tracker.n_tracks}


NEIGHBOUR_CASES = {
    "enter_leave": lambda: neighbour_record(NeighbourTracker(6.0), enter_leave_scans()),
    "clutter_a": lambda: neighbour_record(NeighbourTracker(5.0, confirm_hits=3), clutter_scans(1)),
    "clutter_b": lambda: neighbour_record(NeighbourTracker(5.0, confirm_hits=3), clutter_scans(2)),
    # raycast-like tuning, and range / gate changed on the live tracker at frame 100
    "retuned": lambda: neighbour_record(
        NeighbourTracker(5.0, centroid_offset_m=0.2, confirm_hits=2, timeout_s=0.3, merge_m=0.4),
        clutter_scans(7, steps=250), changes={100: {"range_m": 3.5, "gate_m": 0.4}}),
    "big_grid": lambda: big_record(NeighbourTracker(50.0, confirm_hits=1, confirm_vel_sigma_m_s=math.inf), big_scans()),
}


def payload_inputs(seed: int = 5, steps: int = 700):
    """Detections of a payload swinging 2 m below with misses, six false detections 3 m off
    (gate, then re-init), a 1.2 s outage (timeout, re-acquire), corrupt messages, NaN own
    position, and load-cell readings (taut, slack, released, corrupt)."""
    rng = np.random.default_rng(seed)
    for k in range(steps):
        t = k * 0.02
        rel = np.array([0.3 * np.sin(1.5 * t), 0.2 * np.cos(1.5 * t), -2.0])
        false = 200 <= k < 206
        if false:
            rel = rel + [3.0, 0.0, 0.0]
        d = float(np.linalg.norm(rel)) * (1 + 0.05 * rng.normal())
        b = rel / np.linalg.norm(rel) + rng.normal(0, 0.01, 3)
        det = PayloadDetection(t, True, b, d)
        if (rng.random() < 0.1 and not false) or 400 <= k < 460:
            det = PayloadDetection(t, False) if rng.random() < 0.5 else None
        elif rng.random() < 0.03:
            det = PayloadDetection(t, True, np.array([np.nan, 0.0, -1.0]) if rng.random() < 0.5 else b, -1.0)
        own = np.array([0.5 * t, 0.0, 10.0]) + rng.normal(0, 0.02, 3)
        if rng.random() < 0.02:
            own[0] = np.nan
        cable = rel + [0.0, 0.0, 0.22] + rng.normal(0, 0.02, 3)
        ten = TensionReading(t, 12.0 + rng.normal(0, 0.3) if k % 50 < 45 else 0.5, cable / np.linalg.norm(cable),
                             not 600 <= k < 620)
        if rng.random() < 0.02:
            ten = TensionReading(t, math.nan, cable, True)
        yield det, own, t, ten


def payload_record(tracker: PayloadTracker, inputs) -> dict:
    lost, num = [], []
    for k, (det, own, t, ten) in enumerate(inputs):
        p, v = tracker.update(det, own, t, tension=ten)
        lost.append(p is None)
        if k % EVERY == 0 and p is not None:
            num.append([k] + list(map(float, p)) + list(map(float, v)))
    return {"lost": lost, "numbers": num, "rejected": tracker.rejected, "reinits": tracker.reinits}


def tension_record(est: CableForceEstimator, inputs) -> dict:
    out = []
    for k, (_, _, t, ten) in enumerate(inputs):
        reading = None if k % 37 == 36 or 300 <= k < 330 else ten      # missing readings, a 0.6 s gap
        f = est.update(reading, t)
        if k % 3 == 0:
            out.append(None if f is None else list(map(float, f)) + [est.tension_n, est.attached])
    return {"force": out}


PAYLOAD_CASES = {
    "camera": lambda: payload_record(PayloadTracker(), payload_inputs()),
    "camera_and_cable": lambda: payload_record(PayloadTracker(cable_length_m=2.0, anchor_to_centre_m=0.1),
                                               payload_inputs(6)),
    "tension": lambda: tension_record(CableForceEstimator(), payload_inputs(7)),
}


def facade_record() -> dict:
    """Perception.for_robot over the simulated sensors of a 5-robot swarm (robots 2 and 3
    orbit robot 1, robot 4 comes into range, robot 5 stays out of it), with a perception dropout
    and coasting calls: robot 1's outputs every 5th frame."""
    from sim.sensors import SensorSuite
    from test_sensors import mission, state
    m = mission(5, camera_miss_rate=0.2)
    suite = SensorSuite(m, np.random.default_rng(17))
    per = Perception.for_robot(m, 1)
    rng = np.random.default_rng(18)
    rows = []
    for k in range(250):
        t = 0.02 * k
        c, s = math.cos(0.5 * t), math.sin(0.5 * t)
        pos = np.array([[0.1 * t, 0, 10], [3 * c, 3 * s, 10.2], [-2 * s, 2 * c, 9.9], [12 - 2 * t, 1, 10], [20, 20, 10]])
        pay = np.array([0.2 * math.sin(t), 0.1, 7.8])
        if k == 120:
            suite.set_dropout(0, until_t_s=t + 0.6)
        fr = suite.sample(state(pos, t_s=t, payload=pay, tension=[14.0, 13.0, 12.0, 0.0, 0.0],
                                attached=[k < 200, True, True, False, False]))[0]
        own = pos[0] + rng.normal(0, 0.02, 3)
        out = per.update(fr, own, np.zeros(3))
        if k % 10 == 5:
            out = per.update(None, own, np.zeros(3), t_s=t + 0.01)
        if k % EVERY == 0:
            rows.append({"t": out.t_s, "nb": [[n.track_id] + list(map(float, n.position_m)) + [float(n.age_s)]
                                              for n in out.neighbours],
                         "pay": None if out.payload_position_m is None else list(map(float, out.payload_position_m)),
                         "f": None if out.cable_force_n is None else list(map(float, out.cable_force_n)),
                         "tension": out.tension_n, "attached": out.attached})
    return {"rows": rows}


CASES = {"perception_neighbours": NEIGHBOUR_CASES, "perception_payload": PAYLOAD_CASES,
         "perception_facade": {"swarm5": facade_record}}


@pytest.mark.parametrize("fixture, case", [(f, c) for f, cases in CASES.items() for c in cases])
def test_tracker_reproduces_golden_trajectory(fixture, case):
    want = load(fixture)[case]
    assert_matches(json.loads(json.dumps(rounded(CASES[fixture][case]()))), want, case)


def test_golden_scenarios_exercise_what_they_claim():
    """The fixtures are not trivially empty: tracks come and go, the payload is lost and
    re-acquired, gates reject, the cable is released."""
    nb = load("perception_neighbours")
    ids = {i for frame in nb["enter_leave"]["ids"] for i in frame}
    counts = [len(f) for f in nb["enter_leave"]["ids"]]
    assert len(ids) >= 4 and min(counts[100:]) <= 2 and max(counts) == 3     # entered, left, re-born
    assert max(i for f in nb["clutter_a"]["ids"] for i in f) > 5
    assert len(nb["big_grid"]["ids"][-1]) > 300
    pay = load("perception_payload")
    assert pay["camera"]["rejected"] >= 3 and pay["camera"]["reinits"] >= 1
    assert any(pay["camera"]["lost"]) and not pay["camera"]["lost"][-1]
    forces = pay["tension"]["force"]
    assert any(f is not None and f[3] == 0.0 for f in forces) and any(f is None for f in forces)


if __name__ == "__main__":
    if "--record" not in sys.argv:
        sys.exit("usage: PYTHONPATH=. python tests/test_perception_golden.py --record")
    sys.path.insert(0, str(Path(__file__).parent))
    only = [a for a in sys.argv[1:] if a != "--record"]          # fixture names, default all
    for fixture, cases in CASES.items():
        if only and fixture not in only:
            continue
        save(fixture, {name: make() for name, make in cases.items()})
        print(fixture, (GOLDEN_DIR / f"{fixture}.json").stat().st_size, "bytes")
