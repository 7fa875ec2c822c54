"""Real-time factor of the World alone vs a bare-PyBullet floor, for 1..500 robots.

    PYTHONPATH=. python tools/bench_world.py [--sizes 1 6 10 100 500] [--repeats 3] [--autopilot]

World: sim.world.World stepping rotors (constant hover commands), drag, wind (sim.wind if present:
5 m/s + light turbulence), tension-only cables, payload, collision counting. The autopilot bank
is stepped only with --autopilot (it is engineer C's cost, reported separately).
Floor: the same bodies in the same PyBullet client settings, and per step a plain Python loop
that reads each body (getBasePositionAndOrientation + getBaseVelocity), computes a tension-only
spring per cable with `math`, and applies one force (cable + a constant lift equal to the world's
hover thrust, so the bodies fly the same scenario) and one torque per body; no vehicle logic.
Both are timed in the same process, interleaved, best of --repeats. The machine is shared, so
besides wall-clock RTF the table gives the ratio of process CPU times (time.process_time), which
other processes' load does not inflate.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np
import pybullet as p

from mission.loader import parse_mission
from sim.world import World

DURATION_S = {1: 2.0, 6: 2.0, 10: 2.0, 100: 0.5, 500: 0.2}


def bench_mission(n: int) -> dict:
    """n robots carrying a payload on just-taut cables, in the air. Small swarms: one hook, ring of
    radius 1.2 m, 2.02 m cables, 1 kg/robot (>= 3 kg). Large swarms: a slab with spread anchors
    under a disc layout (2.5 m spacing), 8 m cables, 0.8 kg/robot."""
    if n <= 10:
        length, r, mass = 2.02, 1.2, max(3.0, 1.0 * n)
        payload = {"mass_kg": mass, "size_m": [0.4, 0.4, 0.25], "start_m": [0.0, 0.0, 3.0]}
        a = 2 * np.pi * np.arange(n) / n
        xy = np.stack([r * np.cos(a), r * np.sin(a)], 1) if n > 1 else np.zeros((1, 2))
        dz = math.sqrt(length ** 2 - (r if n > 1 else 0.0) ** 2)
        top = 3.0 + 0.125
        anchors = np.zeros_like(xy)
    else:
        length, spacing = 8.0, 2.5
        k = np.arange(n) + 0.5
        rad = spacing * np.sqrt(k / np.pi) * 1.05
        ang = k * np.pi * (3.0 - np.sqrt(5.0))
        xy = np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1)
        side = 2 * rad.max() / math.sqrt(2) * 1.2
        payload = {"mass_kg": 0.8 * n, "size_m": [side, side, 0.5], "start_m": [0.0, 0.0, 3.0]}
        anchors = np.clip(xy, -0.475 * side, 0.475 * side)
        horiz = np.linalg.norm(xy - anchors, axis=1)
        dz = np.sqrt(np.maximum(length ** 2 - horiz ** 2, 0.25))
        top = 3.0 + 0.25
    z = top + dz + 0.12 + 1e-3  # hook 0.12 m under the CoM, cables 1 mm slack
    z = np.broadcast_to(z, (n,))
    robots = [{"start_m": [float(xy[i, 0]), float(xy[i, 1]), float(z[i])], "cable_length_m": length}
              for i in range(n)]
    return {"name": f"bench_{n}", "payload": payload, "robots": {"list": robots},
            "world": {"wind": {"speed_m_s": 5.0, "direction_deg": 90, "turbulence": "light"}}}


def run_world(world: World, steps: int) -> tuple[float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    world.step(steps)
    return time.perf_counter() - t0, time.process_time() - c0


def run_floor(world: World, steps: int, lengths, k_n_m, lift_n, anchors) -> tuple[float, float]:
    """Bare PyBullet: same bodies, plain per-body loop, tension-only springs in pure Python."""
    c = world.client
    gb, gv, af, at, st = (p.getBasePositionAndOrientation, p.getBaseVelocity, p.applyExternalForce,
                          p.applyExternalTorque, p.stepSimulation)
    wf = p.WORLD_FRAME
    robots, payload = world.robot_ids, world.payload_id
    rows = list(zip(robots, lengths, k_n_m, lift_n, anchors))
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        pp, _q = gb(payload, physicsClientId=c)
        gv(payload, physicsClientId=c)
        fx = fy = fz = 0.0
        for b, length, k, lift, (ax, ay, az) in rows:
            pos, _q = gb(b, physicsClientId=c)
            gv(b, physicsClientId=c)
            dx, dy, dz = pp[0] + ax - pos[0], pp[1] + ay - pos[1], pp[2] + az - pos[2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            t = k * (d - length) / d if d > length else 0.0
            fx, fy, fz = fx - t * dx, fy - t * dy, fz - t * dz
            af(b, -1, (t * dx, t * dy, t * dz + lift), pos, wf, physicsClientId=c)
            at(b, -1, (0.0, 0.0, 0.0), wf, physicsClientId=c)
        af(payload, -1, (fx, fy, fz), pp, wf, physicsClientId=c)
        at(payload, -1, (0.0, 0.0, 0.0), wf, physicsClientId=c)
        st(physicsClientId=c)
    return time.perf_counter() - t0, time.process_time() - c0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 6, 10, 100, 500])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--autopilot", action="store_true", help="also step the AutopilotBank (if present)")
    args = ap.parse_args(argv)
    print(f"{'robots':>6} {'steps':>6} {'world RTF':>10} {'floor RTF':>10} {'world/floor':>12} "
          f"{'world us/step':>14} {'floor us/step':>14} {'cpu world/floor':>16}")
    for n in args.sizes:
        m = parse_mission(bench_mission(n))
        sim_s = DURATION_S.get(n, 0.5 if n < 300 else 0.2)
        steps = int(round(sim_s * m.physics_rate_hz))
        best_w = best_f = cpu_w = cpu_f = float("inf")
        for _ in range(args.repeats):
            w = World(m, autopilot="auto" if args.autopilot else None)
            if args.autopilot and w.autopilot is not None:
                for i in range(n):   # armed and holding position: the bank's full control chain runs
                    w.autopilot.arm(i, force=True)
                    w.autopilot.hold(i)
            w.set_motor_commands(w.hover_command(extra_mass_kg=m.payload.mass_kg / n), settle=True)
            wall, cpu = run_world(w, steps)
            best_w, cpu_w = min(best_w, wall), min(cpu_w, cpu)
            w.close()
            w = World(m, autopilot=None, wind=None)
            lift = (w.robot_mass_kg + m.payload.mass_kg / n) * m.world.gravity_m_s2
            wall, cpu = run_floor(w, steps, w.cables.length_m.tolist(), w.cables.k_n_m.tolist(), lift.tolist(),
                                  (w._anchor_local + [0.0, 0.0, 0.12]).tolist())
            best_f, cpu_f = min(best_f, wall), min(cpu_f, cpu)
            w.close()
        sim = steps * (1.0 / m.physics_rate_hz)
        print(f"{n:>6} {steps:>6} {sim / best_w:>10.2f} {sim / best_f:>10.2f} {best_w / best_f:>12.2f} "
              f"{best_w / steps * 1e6:>14.1f} {best_f / steps * 1e6:>14.1f} {cpu_w / cpu_f:>16.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
