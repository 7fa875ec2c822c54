"""Autopilot bank speed: `python -m sim.autopilot.bench [N ...]` prints CPU time per tick.

Vehicles hover in the air (every module active: estimator noise, HTE, commander, position,
attitude, rate control, mixer) on a frozen truth snapshot, so only the autopilot is timed.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from sim.airframe import load_airframe
from sim.autopilot.bank import AutopilotBank
from sim.state import WorldState


def _hover_truth(n: int, t_s: float) -> WorldState:
    z = np.zeros((n, 3))
    pos = np.column_stack([np.arange(n) * 3.0, np.zeros(n), np.full(n, 5.0)])
    return WorldState(t_s=t_s, robot_pos_m=pos, robot_vel_m_s=z.copy(), robot_quat_xyzw=np.tile([0, 0, 0, 1.0], (n, 1)),
                      robot_omega_rad_s=z.copy(), robot_accel_m_s2=z.copy(), hook_pos_m=pos.copy(),
                      payload_pos_m=np.zeros(3), payload_vel_m_s=np.zeros(3), payload_quat_xyzw=np.array([0, 0, 0, 1.0]),
                      tension_n=np.zeros(n), attached=np.zeros(n, bool), wind_m_s=z.copy(), rotor_speed_rad_s=np.zeros((n, 4)))


def bench(n: int, ticks: int = 1000, dt_s: float = 0.004, repeats: int = 3) -> list[float]:
    """CPU seconds per autopilot tick for n vehicles holding position in the air, one figure
    per repeat of `ticks` ticks (after a warm-up in the same state)."""
    af = load_airframe("quadrotor")
    bank = AutopilotBank(n, af, dt_s, np.random.default_rng(0), np.ones(n), np.full(n, af.mass_kg), 0.02, 488.0)
    bank.update(0.0, _hover_truth(n, 0.0))
    for i in range(n):
        bank.params[i].set("MPC_TKO_RAMP_T", 0.0)     # no ramp: the HTE fuses from the start
        bank.arm(i, force=True)
        bank.takeoff(i, 8.0)                         # above the frozen 5 m truth: climbing
    truth = _hover_truth(n, 0.0)
    k = 0
    for k in range(200):                  # past the takeoff trigger: flying, controllers active
        truth.t_s = (k + 1) * dt_s
        bank.update(truth.t_s, truth)
    assert np.all(bank.commander.takeoff_latched) and np.all(bank.thrust_sp > 0)
    for i in range(n):
        bank.hold(i)                      # hold where the (frozen) truth is: a steady hover
    bank.pos_ctl.reset(np.ones(n, dtype=bool))
    k0 = 201
    for k in range(100):                  # warm-up in the timed state
        truth.t_s = (k0 + k) * dt_s
        bank.update(truth.t_s, truth)
    k0 += 100
    out = []
    for _ in range(repeats):
        t0 = time.process_time()
        for k in range(ticks):
            truth.t_s = (k0 + k) * dt_s
            bank.update(truth.t_s, truth)
        out.append((time.process_time() - t0) / ticks)
        k0 += ticks
    return out


def first_update_s() -> float:
    """CPU seconds of a process's first bank.update: numba compile (cold) or cache load."""
    af = load_airframe("quadrotor")
    bank = AutopilotBank(2, af, 0.004, np.random.default_rng(0), np.ones(2), np.full(2, af.mass_kg), 0.02, 488.0)
    t0 = time.process_time()
    bank.update(0.0, _hover_truth(2, 0.0))
    return time.process_time() - t0


def main(argv: list[str]) -> None:
    sizes = [int(a) for a in argv] or [1, 10, 100, 500]
    print(f"first update (numba compile, or load from cache): {first_update_s():.2f} s CPU")
    print(f"{'vehicles':>8} {'ms/tick':>8} {'median':>8} {'us/vehicle/tick':>16} {'CPU s per sim s @250 Hz':>24}")
    for n in sizes:
        s = sorted(bench(n))
        best, med = s[0], s[len(s) // 2]
        print(f"{n:8d} {1e3 * best:8.3f} {1e3 * med:8.3f} {1e6 * best / n:16.2f} {250 * best:24.3f}")
    print("ms/tick: best of 3 repeats of 1000 ticks (CPU time); median alongside")


if __name__ == "__main__":
    main(sys.argv[1:])
