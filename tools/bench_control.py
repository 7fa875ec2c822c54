"""Cost of one dissipative outer-loop step for one robot, by number of perceived neighbours,
and of the one-off designed-formation computation (shared by all robots of a swarm).

    PYTHONPATH=. python tools/bench_control.py [--repeat 2000]

Prints CPU microseconds (process time: robust to a loaded machine) per `DissipativeController.compute` for 6, 100 and 500 neighbours (the
law is O(neighbours) per robot, vectorised with numpy; no O(n^2) over the swarm at run time).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from flightstack.control import design_for, make_reference
from flightstack.control.dissipative import DissipativeController, resolve_gains
from flightstack.control.types import Neighbour, Observation
from mission.loader import parse_mission


def mission(n: int):
    return parse_mission(dict(
        name=f"bench{n}", payload={"mass_kg": 0.5 * n, "size_m": [0.5, 0.5, 0.3]},
        robots={"count": n, "layout": "disc", "spacing_m": 2.0, "defaults": {"cable_length_m": 2.02}},
        sensors={"lidar_range_m": 1e3}, goals=[{"type": "lift", "altitude_m": 5.0}]))


def bench(n_neighbours: int, repeat: int) -> tuple[float, float]:
    m = mission(n_neighbours + 1)
    t0 = time.process_time()
    design_for(m, resolve_gains(m, 1))
    t_design = time.process_time() - t0
    c = DissipativeController(m, 1)
    ref = make_reference(m).sample(20.0)
    rng = np.random.default_rng(0)
    pos = m.robot_start_positions() + [0.0, 0.0, 3.0]
    nbs = [Neighbour(k, pos[k] + rng.normal(0, 0.05, 3), rng.normal(0, 0.1, 3)) for k in range(1, n_neighbours + 1)]
    obs = Observation(0.0, pos[0], np.zeros(3), nbs, np.array([0.0, 0.0, 1.0]), np.zeros(3),
                      np.array([0.0, 0.0, -5.0]), True)
    for _ in range(20):
        c.compute(obs, ref)
    t0 = time.process_time()
    for k in range(repeat):
        obs.t_s = 0.02 * k
        c.compute(obs, ref)
    return (time.process_time() - t0) / repeat, t_design


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2000)
    args = ap.parse_args()
    print(f"{'neighbours':>10} {'compute (us)':>13} {'design, once (ms)':>18}")
    for n in (6, 100, 500):
        per, design = bench(n, args.repeat)
        print(f"{n:>10} {per * 1e6:>13.1f} {design * 1e3:>18.1f}")


if __name__ == "__main__":
    main()
