"""CPU cost of the World's own work per physics step vs a bare-PyBullet floor, for 1..500 robots.

    PYTHONPATH=. python tools/bench_world.py [--sizes 1 6 10 100 500] [--repeats 3] [--autopilot]

Scenario: n robots carrying a payload on taut cables, in the air, in 5 m/s wind with light
turbulence, for DURATION_S. The robots are flown by `HoverPD`, a few-numpy-op position/attitude
PD stand-in for the autopilot bank (without a controller the open-loop swarm flips and crashes
within ~1 s, and a floor of bodies lying on the ground is a different, contact-heavy job).

World: sim.world.World.step() with HoverPD as its `autopilot` (so the world also builds the
WorldState snapshot at the autopilot rate, as it does for the real bank), wind, drag, rotors,
cables, collision counting. The controller's own time is measured around each `update` call and
subtracted: "world" is the world's own work.
Bank (--autopilot): the same flight re-run with the real sim.autopilot.bank.AutopilotBank called
on the same states at the same rate (its commands are discarded: HoverPD keeps flying, so the
bank sees a realistic flight); only its update time is reported, per physics step.

Floor: the irreducible PyBullet work for the SAME motion: a second client with the same bodies
(same construction and settings) replays the forces and torques the world applied, step by step
(precomputed Python lists), doing per step exactly stepSimulation plus, per body, one
getBasePositionAndOrientation, one getBaseVelocity, one applyExternalForce and one
applyExternalTorque - the calls any world built on this engine must make (pybullet 3.2.7 has no
batch call for base states of many bodies, and none for external forces). Replaying gives the
same trajectory (the script checks it), so both do the same contact work. The floor has no
arithmetic at all; an earlier floor computed tension-only springs in plain Python and flew a
different (crashing) scenario, which flattered the ratio.

Floor "loop" (the issue's definition: same bodies, cable forces applied in a plain loop, no vehicle
logic): the replay above plus, per step, each cable's tension-only spring-damper computed in plain
Python from the states just read (hook offsets, stretch, rate, clamp at zero) and added to the
robot's and the payload's force lists. These forces are computed but not applied (the replayed
forces already contain the world's cable forces), so the trajectory stays the world's and the
extra cost is exactly the loop's. Both ratios are
printed; the strict one is the harder target.

Real-time factors (simulated s per CPU s) are printed for the world alone and for the world + bank.

All figures are process CPU time (time.process_time), best of --repeats: the machine is shared.
"""
from __future__ import annotations

import argparse
import gc
import math
import time

import numpy as np
import pybullet as p

from mission.loader import parse_mission
from sim.world import World, quat_to_rot

DURATION_S = {1: 2.0, 6: 2.0, 10: 2.0, 100: 0.5, 500: 0.2}
SETTLE_S = 0.3   # see _quiet_gc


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


class HoverPD:
    """Autopilot stand-in: holds each robot at its start position (PD on position -> thrust
    vector, PD on attitude -> torques, exact inverse of the rotor wrench matrix), carrying its
    share of the payload. Records the commands it returns (`log`)."""

    def __init__(self, world: World, payload_share_kg: float):
        s = world.state()
        self.p_ref = s.robot_pos_m.copy()
        self.m = world.robot_mass_kg + payload_share_kg
        self.g = world._g
        self.J = np.asarray(world.airframe.inertia_kg_m2, dtype=float)
        self.Winv = np.linalg.inv(world.rotors.W[:, 2:6])       # [T, tau_x, tau_y, tau_z] -> w^2
        self.scale_w2 = (world.thrust_scale * world.rotors.w_max ** 2)[:, None]
        self.log: list[np.ndarray] = []

    def update(self, t_s: float, s) -> np.ndarray:
        a = 4.0 * (self.p_ref - s.robot_pos_m) - 3.5 * s.robot_vel_m_s
        a[:, 2] += self.g
        f_des = a * self.m[:, None]
        R = quat_to_rot(s.robot_quat_xyzw)
        zb = R[:, :, 2]
        z_des = f_des / np.linalg.norm(f_des, axis=1, keepdims=True)
        e_b = np.einsum("nji,nj->ni", R, np.cross(zb, z_des))          # attitude error, body
        tau = self.J * (150.0 * e_b - 25.0 * s.robot_omega_rad_s)
        wrench = np.concatenate([np.einsum("ij,ij->i", f_des, zb)[:, None], tau], 1)
        cmd = np.clip((wrench @ self.Winv) / self.scale_w2, 0.0, 1.0)
        self.log.append(cmd)
        return cmd


class Replay:
    """Returns recorded commands in order: the world's own cost with a free command source."""

    def __init__(self, log):
        self._it = iter(log)

    def update(self, t_s: float, s) -> np.ndarray:
        return next(self._it)


class BankAlongside:
    """Calls the real AutopilotBank on the world's states (timed), returns HoverPD's commands."""

    def __init__(self, bank, pd: HoverPD):
        self.bank, self.pd = bank, pd
        self.cpu_s = 0.0
        self._warm = False

    def update(self, t_s: float, s) -> np.ndarray:
        if not self._warm:             # the first call loads (or compiles) the numba kernels: not timed
            self.bank.update(t_s, s)
            self._warm = True
            return self.pd.update(t_s, s)
        c0 = time.process_time()
        self.bank.update(t_s, s)
        self.cpu_s += time.process_time() - c0
        return self.pd.update(t_s, s)


def _world(m, n: int) -> World:
    w = World(m, autopilot=None)
    w.set_motor_commands(w.hover_command(extra_mass_kg=m.payload.mass_kg / n), settle=True)
    return w


def _quiet_gc() -> None:
    """Collect, then freeze everything alive (the recorded commands/forces: ~1e5 lists) so the
    cyclic GC does not rescan them during the timed loop: the same for world and floor. Then wait
    SETTLE_S: building a World with turbulence runs small LAPACK calls (scipy expm, eigh in the
    Dryden model) that wake OpenBLAS's worker threads, which spin for ~0.1 s; process_time
    counts them, and without the wait they were charged to the world's first ~2 s of steps
    (a 1-robot world measured 15-32 us/step at random; the floor builds no wind)."""
    gc.collect()
    gc.freeze()
    time.sleep(SETTLE_S)


def record(m, n: int, steps: int, bank: bool) -> dict:
    """Fly the scenario with HoverPD (and the real bank alongside, timed, if `bank`), recording
    the commands and the force/torque the world applied at every step (untimed)."""
    w = _world(m, n)
    pd = HoverPD(w, m.payload.mass_kg / n)
    w.autopilot = pd
    if bank:
        from sim.autopilot.bank import AutopilotBank
        b = AutopilotBank(n, w.airframe, w.dt_s * w.ap_every, np.random.default_rng(1), w.thrust_scale.copy(),
                          w.robot_mass_kg.copy(), m.sensors.gnss_noise_m, m.home.alt_m)
        for i in range(n):      # armed, holding: its whole control chain runs
            b.arm(i, force=True)
            b.hold(i)
        w.autopilot = BankAlongside(b, pd)
        time.sleep(SETTLE_S)     # see _quiet_gc: the bank's time is measured in this loop
    forces = []
    for _ in range(steps):
        w.step(1)
        forces.append((w._force.tolist(), w._torque.tolist()))
    s = w.state()
    out = {"cmds": pd.log, "forces": forces, "final": np.concatenate([s.robot_pos_m.ravel(), s.payload_pos_m]),
           "tension_n": float(s.tension_n.mean()), "z_min_m": float(s.robot_pos_m[:, 2].min()),
           "payload_z_m": float(s.payload_pos_m[2]), "bank_s": w.autopilot.cpu_s if bank else float("nan")}
    w.close()
    return out


def run_world(m, n: int, steps: int, cmds) -> tuple[float, np.ndarray]:
    """CPU time of World.step over the flight, commands replayed; final positions."""
    w = _world(m, n)
    w.autopilot = Replay(cmds)
    _quiet_gc()
    c0 = time.process_time()
    w.step(steps)
    cpu = time.process_time() - c0
    s = w.state()
    w.close()
    return cpu, np.concatenate([s.robot_pos_m.ravel(), s.payload_pos_m])


def run_floor(m, forces) -> tuple[float, np.ndarray]:
    """Bare PyBullet replay of the recorded forces: the calls only, no arithmetic."""
    w = World(m, autopilot=None, wind=None)
    c, ids = w.client, w.body_ids
    gb, gv, af, at, st = (p.getBasePositionAndOrientation, p.getBaseVelocity, p.applyExternalForce,
                          p.applyExternalTorque, p.stepSimulation)
    wf = p.WORLD_FRAME
    pos = [gb(b, c)[0] for b in ids]
    _quiet_gc()
    c0 = time.process_time()
    for fs, ts in forces:
        for b, f, t, x in zip(ids, fs, ts, pos):
            af(b, -1, f, x, wf, c)      # positional client id: keywords cost ~0.3 us per call
            at(b, -1, t, wf, c)
        st(c)
        pos = []
        for b in ids:
            x, _q = gb(b, c)
            gv(b, c)
            pos.append(x)
    cpu = time.process_time() - c0
    final = np.array(pos).ravel()
    w.close()
    return cpu, final


def run_floor_loop(m, forces, n: int) -> float:
    """The replay plus a plain-Python tension-only spring-damper per cable (see module doc)."""
    w = World(m, autopilot=None, wind=None)
    c, ids = w.client, w.body_ids
    cab = w.cables
    k = [float(x) for x in cab.k_n_m]
    cd = [float(x) for x in cab.c_n_s_m]
    l0 = [float(x) for x in cab.length_m]
    hook_dz = -float(m.controller.hook_below_robot_m)
    gb, gv, af, at, st = (p.getBasePositionAndOrientation, p.getBaseVelocity, p.applyExternalForce,
                          p.applyExternalTorque, p.stepSimulation)
    wf = p.WORLD_FRAME
    pay = len(ids) - 1
    pos = [gb(b, c)[0] for b in ids]
    vel = [gv(b, c)[0] for b in ids]
    _quiet_gc()
    c0 = time.process_time()
    for fs, ts in forces:
        px, py, pz = pos[pay]
        vx, vy, vz = vel[pay]
        fp = [0.0, 0.0, 0.0]
        fc = [None] * n                 # computed, not applied: the replayed forces already hold them
        for i in range(n):
            x, y, z = pos[i]
            dx, dy, dz = px - x, py - y, pz - (z + hook_dz)
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            stretch = d - l0[i]
            if stretch <= 0.0 or d < 1e-9:
                continue
            ux, uy, uz = dx / d, dy / d, dz / d
            a, b_, e = vel[i]
            rate = (vx - a) * ux + (vy - b_) * uy + (vz - e) * uz
            t = max(0.0, k[i] * stretch + cd[i] * rate)
            fc[i] = (t * ux, t * uy, t * uz)
            fp[0] -= t * ux
            fp[1] -= t * uy
            fp[2] -= t * uz
        for b, f, t, x in zip(ids, fs, ts, pos):
            af(b, -1, f, x, wf, c)
            at(b, -1, t, wf, c)
        st(c)
        pos, vel = [], []
        for b in ids:
            x, _q = gb(b, c)
            v, _w = gv(b, c)
            pos.append(x)
            vel.append(v)
    cpu = time.process_time() - c0
    w.close()
    return cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 6, 10, 100, 500])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--autopilot", action="store_true", help="also time the real AutopilotBank")
    args = ap.parse_args(argv)
    print(f"{'robots':>6} {'steps':>6} {'world us/step':>14} {'floor us/step':>14} {'world/floor':>12} "
          f"{'loop floor us':>14} {'world/loop':>11} {'world RTF':>10} {'bank us/step':>13} {'world+bank RTF':>15} "
          f"{'replay dx m':>12} {'T mean N':>9} {'robot z min':>12} {'payload z':>10}")
    for n in args.sizes:
        m = parse_mission(bench_mission(n))
        steps = int(round(DURATION_S.get(n, 0.5 if n < 300 else 0.2) * m.physics_rate_hz))
        r = record(m, n, steps, args.autopilot)
        best_w = best_f = best_l = float("inf")
        dx = 0.0
        for _ in range(args.repeats):
            cpu_w, final_w = run_world(m, n, steps, r["cmds"])
            cpu_f, final_f = run_floor(m, r["forces"])
            cpu_l = run_floor_loop(m, r["forces"], n)
            best_w, best_f, best_l = min(best_w, cpu_w), min(best_f, cpu_f), min(best_l, cpu_l)
            dx = max(dx, float(np.abs(final_w - r["final"]).max()), float(np.abs(final_f[:3 * n + 3] - r["final"]).max()))
        sim_s = steps / m.physics_rate_hz
        bank_s = r["bank_s"] if r["bank_s"] == r["bank_s"] else 0.0
        print(f"{n:>6} {steps:>6} {best_w / steps * 1e6:>14.1f} {best_f / steps * 1e6:>14.1f} "
              f"{best_w / best_f:>12.2f} {best_l / steps * 1e6:>14.1f} {best_w / best_l:>11.2f} {sim_s / best_w:>10.1f} "
              f"{r['bank_s'] / steps * 1e6:>13.1f} {sim_s / (best_w + bank_s):>15.1f} {dx:>12.1e} {r['tension_n']:>9.1f} "
              f"{r['z_min_m']:>12.2f} {r['payload_z_m']:>10.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
