"""gym-pybullet-drones' PID hover, timed as tools/bench_scale.py times swarmlift: the reference
point of issue 15's table. Runs under a Python that has gym-pybullet-drones installed (a separate
venv: it is no dependency of this project), imports nothing of this project, prints one JSON list.

    /path/to/venv/bin/python tools/bench_gpd.py --sizes 6 10 100 --sim-s 12 12 3

Per size: `CtrlAviary` (cf2x, PYB physics, no GUI, no obstacles) at 500 Hz physics / 50 Hz control,
the drones on a square grid 0.5 m apart on the ground, each with its own `DSLPIDControl` taking off
to hover 1 m above its start (the library's PID example without the circle, the logger or plots).
Real-time factor = simulated s / wall s (and per CPU s, `time.process_time`) of the stepping loop
only: building and resetting the environment is start-up, reported apart.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import sys
import time

PHYSICS_HZ = 500
CONTROL_HZ = 50
SPACING_M = 0.5
HOVER_Z_M = 1.0


def run(n: int, sim_s: float) -> dict:
    import numpy as np
    from gym_pybullet_drones.control.DSLPIDControl import DSLPIDControl
    from gym_pybullet_drones.envs.CtrlAviary import CtrlAviary
    from gym_pybullet_drones.utils.enums import DroneModel, Physics

    w0, c0 = time.perf_counter(), time.process_time()
    side = math.ceil(math.sqrt(n))
    xy = np.array([[SPACING_M * (k % side), SPACING_M * (k // side)] for k in range(n)])
    init = np.column_stack([xy, np.full(n, 0.1)])
    env = CtrlAviary(drone_model=DroneModel.CF2X, num_drones=n, initial_xyzs=init, physics=Physics.PYB,
                     pyb_freq=PHYSICS_HZ, ctrl_freq=CONTROL_HZ, gui=False, obstacles=False, user_debug_gui=False)
    ctrl = [DSLPIDControl(drone_model=DroneModel.CF2X) for _ in range(n)]
    target = np.column_stack([xy, np.full(n, HOVER_Z_M)])
    action = np.zeros((n, 4))
    obs, _ = env.reset()
    ticks = round(sim_s * CONTROL_HZ)
    w1, c1 = time.perf_counter(), time.process_time()
    for _ in range(ticks):
        obs, _r, _term, _trunc, _info = env.step(action)
        for j in range(n):
            action[j], _, _ = ctrl[j].computeControlFromState(control_timestep=env.CTRL_TIMESTEP, state=obs[j],
                                                              target_pos=target[j])
    w2, c2 = time.perf_counter(), time.process_time()
    z = obs[:, 2]
    env.close()
    sim = ticks / CONTROL_HZ
    return {"robots": n, "sim_s": sim, "startup_wall_s": w1 - w0, "startup_cpu_s": c1 - c0,
            "flight_wall_s": w2 - w1, "flight_cpu_s": c2 - c1, "rtf_wall": sim / max(w2 - w1, 1e-9),
            "rtf_cpu": sim / max(c2 - c1, 1e-9), "final_z_min_m": float(z.min()), "final_z_max_m": float(z.max()),
            "load_1min": os.getloadavg()[0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 10, 100])
    ap.add_argument("--sim-s", type=float, nargs="+", default=None,
                    help="simulated seconds per size (one value for all, or one per size)")
    args = ap.parse_args(argv)
    sims = args.sim_s or [12.0 if n <= 10 else 3.0 for n in args.sizes]
    if len(sims) == 1:
        sims = sims * len(args.sizes)
    if len(sims) != len(args.sizes) or any(n < 1 for n in args.sizes) or any(s <= 0 for s in sims):
        ap.error(f"--sizes {args.sizes} / --sim-s {sims}: counts >= 1, one duration > 0 per size (or one for all)")
    out = []
    for n, s in zip(args.sizes, sims):
        with contextlib.redirect_stdout(io.StringIO()):      # the library prints its set-up
            out.append(run(n, s))
    json.dump(out, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
