"""Cost of the simulated sensors and of the flight stack's perception, per robot per control step.

    PYTHONPATH=. python tools/bench_perception.py [--sizes 6 100 500] [--range 8] [--steps 30] [--before REV]

Robots stand on a square grid (spacing --spacing m, 10 m altitude, +-0.3 m jitter, small moving
drift), so the neighbour density is the same for every swarm size: if the neighbour search were
O(N^2) the per-robot sensor cost would grow with N; it stays flat. Sensor side: one batched
`SensorSuite.sample` (geometric LiDAR + camera + load cell) for the whole swarm, divided by N.
Processing side: `Perception.update` (clustering, track association, Kalman filters, payload and
cable filters) of up to --probe robots, per robot. Also prints the wind field's cost for N + 1 bodies.
Times are process CPU time (time.process_time), so other jobs on the machine do not inflate them
(much: a loaded machine still slows every process down). The controller is not involved.

--before REV (a git revision, e.g. cd117fe) also runs this same script against that revision's
sim/, flightstack/, mission/ and protocol/ (`git archive` into a temporary folder, in a
subprocess), size by size alternating with the working tree, and prints both with the ratio. The first frames (numba
kernels loading from their cache, ~0.5 s CPU once per process) are excluded as warm-up.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from flightstack.perception import Perception
from mission.schema import Mission, Wind
from sim.sensors import SensorSuite
from sim.state import WorldState
from sim.wind import WindField

DT_S = 0.02


def grid(n: int, spacing_m: float, rng: np.random.Generator) -> np.ndarray:
    side = int(np.ceil(np.sqrt(n)))
    ij = np.array([(i, j) for i in range(side) for j in range(side)][:n], dtype=float)
    xy = (ij - ij.mean(axis=0)) * spacing_m
    return np.c_[xy, np.full(n, 10.0)] + rng.uniform(-0.3, 0.3, (n, 3))


def world_state(t_s: float, pos: np.ndarray, payload: np.ndarray) -> WorldState:
    n = len(pos)
    z = np.zeros((n, 3))
    return WorldState(t_s=t_s, robot_pos_m=pos, robot_vel_m_s=z, robot_quat_xyzw=np.tile([0, 0, 0, 1.0], (n, 1)),
                      robot_omega_rad_s=z, robot_accel_m_s2=z, hook_pos_m=pos - [0, 0, 0.12],
                      payload_pos_m=payload, payload_vel_m_s=np.zeros(3), payload_quat_xyzw=np.array([0, 0, 0, 1.0]),
                      tension_n=np.full(n, 10.0), attached=np.ones(n, bool), wind_m_s=z,
                      rotor_speed_rad_s=np.zeros((n, 4)))


class _Estimate:
    """What SensorSuite.sample reads from an autopilot estimate: the attitude (slightly wrong)."""

    def __init__(self, q_wxyz):
        self.quaternion_wxyz = q_wxyz


def bench(n: int, range_m: float, spacing_m: float, steps: int, probe: int) -> dict:
    rng = np.random.default_rng(n)
    m = Mission.model_validate(dict(name="bench", payload=dict(mass_kg=5.0), robots=dict(count=n),
                                    sensors=dict(lidar_range_m=range_m)))
    suite = SensorSuite(m, np.random.default_rng(1))
    base = grid(n, spacing_m, rng)
    drift = rng.normal(0, 0.2, (n, 3)) * [1, 1, 0.2]
    payload = np.array([0.0, 0.0, 8.0])
    probes = np.linspace(0, n - 1, min(n, probe)).astype(int)
    per = {int(i): Perception.for_robot(m, int(i) + 1) for i in probes}
    tilt = rng.normal(0, 0.01, (n, 3))
    estimates = [_Estimate(np.r_[1.0, tilt[i]] / np.linalg.norm(np.r_[1.0, tilt[i]])) for i in range(n)]
    t_sense, t_proc, n_nb, n_pts = [], [], [], []
    warm = 5
    for k in range(steps + warm):
        t = k * DT_S
        pos = base + drift * t
        st = world_state(t, pos, payload)
        t0 = time.process_time()
        frames = suite.sample(st, estimates)
        t1 = time.process_time()
        for i in probes:
            per[int(i)].update(frames[i], pos[i], drift[i])
        t2 = time.process_time()
        if k >= warm:
            t_sense.append((t1 - t0) / n)
            t_proc.append((t2 - t1) / len(probes))
            n_nb.append(np.mean([len(per[int(i)].last.neighbours) for i in probes]))
            n_pts.append(np.mean([len(frames[i].lidar.points_m) for i in probes]))
    wind = WindField(Wind(speed_m_s=6.7, turbulence="moderate"), np.random.default_rng(0), 0.002)
    bodies = np.r_[base, [payload]]
    wind.sample(0.0, bodies)
    t0 = time.process_time()
    for k in range(2000):
        wind.sample(k * 0.002, bodies)
    t_wind = (time.process_time() - t0) / 2000
    return dict(n=n, sense_us=1e6 * np.median(t_sense), proc_us=1e6 * np.median(t_proc),
                neighbours=float(np.mean(n_nb)), points=float(np.mean(n_pts)), wind_us=1e6 * t_wind,
                probes=len(probes))


def _run_before(rev: str, args: list[str], tmp: str) -> dict:
    """This script's figures (--json) against revision rev's code, in a subprocess."""
    root = Path(__file__).resolve().parents[1]
    src = Path(tmp) / "src"
    if not src.exists():
        src.mkdir()
        tar = subprocess.run(["git", "-C", str(root), "archive", rev, "sim", "flightstack", "mission", "protocol", "urdf"],
                             check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(src)], input=tar, check=True)
    env = dict(os.environ, PYTHONPATH=str(src))
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--json", *args], env=env, cwd=tmp,
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 100, 500])
    ap.add_argument("--range", type=float, default=8.0, help="LiDAR / perception range, m")
    ap.add_argument("--spacing", type=float, default=2.0, help="grid spacing, m")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--probe", type=int, default=40, help="robots whose perception is timed")
    ap.add_argument("--before", metavar="REV", help="also measure this git revision (e.g. cd117fe) for comparison")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)   # one JSON line (used by --before)
    a = ap.parse_args(argv)
    common = ["--range", str(a.range), "--spacing", str(a.spacing), "--steps", str(a.steps), "--probe", str(a.probe)]
    if a.json:
        print(json.dumps([bench(n, a.range, a.spacing, a.steps, a.probe) for n in a.sizes]))
        return
    if a.before:
        _compare(a, common)
        return
    print(f"geometric LiDAR, range {a.range} m, grid spacing {a.spacing} m, {a.steps} control steps "
          f"of {DT_S * 1e3:.0f} ms (median)")
    print(f"{'robots':>6} {'neighbours':>10} {'points':>7} {'sensors us/robot':>17} "
          f"{'perception us/robot':>20} {'swarm ms/step':>14} {'wind us/step':>13}")
    for n in a.sizes:
        r = bench(n, a.range, a.spacing, a.steps, a.probe)
        total_ms = (r["sense_us"] + r["proc_us"]) * n / 1e3
        print(f"{n:>6} {r['neighbours']:>10.1f} {r['points']:>7.1f} {r['sense_us']:>17.1f} "
              f"{r['proc_us']:>20.1f} {total_ms:>14.1f} {r['wind_us']:>13.1f}")


def _compare(a, common: list[str]) -> None:
    print(f"geometric LiDAR, range {a.range} m, grid spacing {a.spacing} m, {a.steps} control steps; "
          f"CPU us per robot per frame (median), sensors + perception; before = {a.before}, after = working tree")
    print(f"{'robots':>6} {'neighbours':>10} {'sensors before':>15} {'after':>7} {'perception before':>18} "
          f"{'after':>7} {'total before':>13} {'after':>7} {'ratio':>6}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in a.sizes:           # alternate old / new per size: machine load hits both alike
            b = _run_before(a.before, ["--sizes", str(n), *common], tmp)[0]
            r = bench(n, a.range, a.spacing, a.steps, a.probe)
            tb, ta = b["sense_us"] + b["proc_us"], r["sense_us"] + r["proc_us"]
            print(f"{n:>6} {r['neighbours']:>10.1f} {b['sense_us']:>15.1f} {r['sense_us']:>7.1f} "
                  f"{b['proc_us']:>18.1f} {r['proc_us']:>7.1f} {tb:>13.1f} {ta:>7.1f} {tb / ta:>6.2f}")


if __name__ == "__main__":
    main()
