"""Fly a mission in full physics (lockstep World + PX4-like autopilots + MAVLink endpoints +
memory links) with the real Agent, and print what the agents saw once a second plus the
summary. For tuning the outer loop against realistic dynamics.

    PYTHONPATH=. python tools/try_agent_flight.py mission/hover_short.yaml [--duration 40] [--set k=v ...]

--set overrides controller fields (`--set tilt_max_deg=30 --set gains.k_i=25`).
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from flightstack.agent import Agent
from mission.loader import load_mission, parse_mission
from sim.swarm import SimulatedSwarm
from swarmlift.fly import fly, memory_link_agent


def _override(mission, sets):
    d = mission.model_dump(by_alias=True, exclude_none=True)
    for s in sets:
        key, val = s.split("=", 1)
        node = d["controller"]
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = json.loads(val) if val[:1] in "0123456789-[{tf" else val
    return parse_mission(d)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("mission")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--every", type=float, default=1.0, help="print period (s, simulated)")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--verbose", action="store_true", help="per-robot lines (+ simulator truth for comparison)")
    args = ap.parse_args()
    mission = _override(load_mission(args.mission), args.set)
    agents = []
    last = [-1e9]

    def make_agent(m, k, transport) -> Agent:
        a = memory_link_agent(m, k, transport)
        agents.append(a)
        if k == m.robot_count:     # the last agent prints the swarm's line
            step = a.step

            def step_and_print(now_s):
                step(now_s)
                if now_s - last[0] >= args.every:
                    last[0] = now_s
                    st = [g.status for g in agents]
                    ph = ",".join(sorted({s.phase.value for s in st}))
                    pr = st[0].payload_ref_m
                    ten = [f"{s.tension_n:5.1f}" for s in st]
                    z = [f"{g.link.telemetry.position_m[2]:5.2f}" for g in agents]
                    sat = sum(bool(s.saturated) for s in st)
                    if args.verbose and swarms:
                        ws = swarms[0].truth()
                        tt = ws.tension_n
                        for g in agents:
                            s, tr = g.status, g.ctrl.__dict__
                            pp = g._perc.payload_position_m if g._perc is not None else None
                            print(f"   r{g.plan.robot} {s.phase.value:10s} z={g.link.telemetry.position_m[2]:5.2f} "
                                  f"a={np.round(s.a_cmd_m_s2, 2) if s.a_cmd_m_s2 is not None else None} "
                                  f"Tp={s.tension_n:5.1f} Tt={tt[g.plan.index] if tt is not None else float('nan'):5.1f} "
                                  f"hold={tr.get('_hold_n', 0):5.1f} pay_p={np.round(pp, 2) if pp is not None else None}")
                            lt = tr.get("last_terms")
                            if lt:
                                print("      " + " ".join(f"{k}={np.round(lt[k], 2)}" for k in
                                      ("spring_nodes", "spring_robot", "tension_ff", "yield_m", "l_i", "l_i0",
                                       "tension_nominal_n", "centre_shift_m", "m_eff") if k in lt))
                        print(f"   payload truth {np.round(ws.payload_pos_m, 2)}")
                        rel = ws.robot_pos_m - ws.payload_pos_m
                        ang = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
                        print(f"   truth robot-payload: r={np.round(np.hypot(rel[:, 0], rel[:, 1]), 2)} "
                              f"dz={np.round(rel[:, 2], 2)} az={np.round(ang, 0)}")
                    print(f"t={now_s:6.1f} {ph:28s} ref={np.round(pr, 2) if pr is not None else None} "
                          f"T=[{' '.join(ten)}] z=[{' '.join(z)}] sat={sat}", flush=True)
            a.step = step_and_print
        return a

    swarms = []

    def make_swarm(m, seed, gui=False) -> SimulatedSwarm:
        swarms.append(SimulatedSwarm.lockstep(m, seed, gui=gui))
        return swarms[-1]
    t0 = time.perf_counter()
    summary = fly(mission, None, args.seed, duration_s=args.duration, make_swarm=make_swarm, make_agent=make_agent)
    wall = time.perf_counter() - t0
    keys = [k for k in summary if k not in ("events",)]
    print(json.dumps({k: summary[k] for k in keys}, indent=1, default=str)[:4000])
    print("events:", json.dumps(summary.get("events", [])[:30], default=str)[:2000])
    print(f"wall {wall:.1f} s")


if __name__ == "__main__":
    main()
