"""Cost of one outer-loop step for one robot, by number of perceived neighbours, and of the
one-off designed-formation computation (shared by all robots of a swarm).

    PYTHONPATH=. python tools/bench_control.py [--repeat 2000]

Prints CPU microseconds (process time: robust to a loaded machine; best of 3) per `compute` of the
dissipative law (one numba kernel per step, control/kernels.py) and of the two baselines
(formation: control/formation_kernels.py + scipy's assignment) for 6,
100 and 500 neighbours (O(neighbours) per robot; no O(n^2) over the swarm at run time), and per
ruckig reference step (`ReferenceGenerator.sample` advancing one control period).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from flightstack.control import make_reference
from flightstack.plan import build_plan
from flightstack.control.baselines import FormationController, PayloadLeaderController
from flightstack.control.dissipative import DissipativeController
from flightstack.control.types import Neighbour, Observation
from mission.loader import parse_mission


def mission(n: int):
    return parse_mission(dict(
        name=f"bench{n}", payload={"mass_kg": 0.5 * n, "size_m": [0.5, 0.5, 0.3]},
        robots={"count": n, "layout": "disc", "spacing_m": 2.0, "defaults": {"cable_length_m": 2.02}},
        sensors={"lidar_range_m": 1e3}, goals=[{"type": "lift", "altitude_m": 5.0}]))


def _per_call(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(3):
        t0 = time.process_time()
        for k in range(repeat):
            fn(k)
        best = min(best, (time.process_time() - t0) / repeat)
    return best


def bench(n_neighbours: int, repeat: int) -> dict:
    m = mission(n_neighbours + 1)
    t0 = time.process_time()
    design = build_plan(m, 1).design
    out = {"design, once (ms)": (time.process_time() - t0) * 1e3}
    ref = make_reference(build_plan(m, 1)).sample(20.0)
    rng = np.random.default_rng(0)
    pos = m.robot_start_positions() + [0.0, 0.0, 3.0]
    nbs = [Neighbour(k, pos[k] + rng.normal(0, 0.05, 3), rng.normal(0, 0.1, 3)) for k in range(1, n_neighbours + 1)]
    obs = Observation(0.0, pos[0], np.zeros(3), nbs, np.array([0.0, 0.0, 1.0]), np.zeros(3),
                      np.array([0.0, 0.0, -5.0]), True)
    for name, cls in (("dissipative (us)", DissipativeController), ("formation (us)", FormationController),
                      ("leader (us)", PayloadLeaderController)):
        c = cls(m, 1, design)
        for _ in range(20):
            c.compute(obs, ref)

        def step(k, c=c):
            obs.t_s = 0.02 * k
            c.compute(obs, ref)
        out[name] = _per_call(step, repeat) * 1e6
    return out


def bench_reference(repeat: int) -> float:
    """Per sample() that advances ruckig by one control period (a 10 m move, mid-course)."""
    m = parse_mission(dict(name="bench_ref", payload={"mass_kg": 2.0, "size_m": [0.5, 0.5, 0.3]},
                           robots={"count": 4, "layout": "disc", "spacing_m": 2.0},
                           goals=[{"type": "lift", "altitude_m": 3.0}, {"type": "goto", "position_m": [400.0, 0, 3.0]}]))
    gen = make_reference(build_plan(m, 1))
    dt = 1.0 / m.controller.control_rate_hz
    t0 = m.controller.transport_start_s + 30.0
    gen.sample(t0)
    state = {"t": t0}

    def step(k):
        state["t"] += dt
        gen.sample(state["t"])
    return _per_call(step, repeat) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2000)
    args = ap.parse_args()
    rows = {n: bench(n, args.repeat) for n in (6, 100, 500)}
    cols = list(rows[6])
    print(f"{'neighbours':>10} " + " ".join(f"{c:>18}" for c in cols))
    for n, r in rows.items():
        print(f"{n:>10} " + " ".join(f"{r[c]:>18.1f}" for c in cols))
    print(f"reference sample, one ruckig step: {bench_reference(args.repeat):.1f} us")


if __name__ == "__main__":
    main()
