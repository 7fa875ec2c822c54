"""Fly a mission with every robot's law terms logged, and read how a robot answers its cable's pull.

    PYTHONPATH=. python tools/law_terms.py fly MISSION --out DIR [--seed S] [--px4] [--set gains.k=v ...]
    PYTHONPATH=. python tools/law_terms.py pull-response DIR/terms.json [--from 25] [--to 90]

`fly` is `swarmlift fly` (lockstep; `--px4`: real PX4 with the quiescence barrier, SWARMLIFT_PX4)
with each agent's `OuterLoop.compute` wrapped: per control step and robot, the observation (own
position, perceived payload and neighbours) and the kernel's output terms go to DIR/terms.json;
the flight itself is unchanged (the wrapper only reads). `pull-response`: per robot, the least-squares
slope of the vertical acceleration the law did not command (own position twice differenced over
0.2 s, minus the setpoint) on the change of its vertical cable pull against a 3 s low-pass (the pull
from m_eff: valid with pull_change_tau_s off), x m_eff: 1 = the whole change goes into the robot's
vertical motion, 0 = the autopilot absorbs it (docs/CONTROL.md "The climb on an unloading cable").
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

VECTORS = ("spring_nodes", "damping_nodes", "friction", "separation", "spring_robot", "damping_robot",
           "tension_ff", "hold", "acceleration_m_s2", "virtual_node_m")
SCALARS = ("k_d", "l_i", "l_i0", "yield_m", "yield_p_m", "yield_i_m", "tension_n", "tension_nominal_n",
           "neighbours_used", "m_eff", "saturated")
SLOW_TAU_S = 3.0


def fly_logged(args) -> None:
    from mission.loader import load_mission, parse_mission
    from swarmlift.fly import fly, memory_link_agent
    m = load_mission(args.mission)
    if args.set:
        d = m.model_dump(by_alias=True, exclude_none=True)
        for item in args.set:
            key, val = item.split("=", 1)
            node = d["controller"]
            *parents, leaf = key.split(".")
            for p in parents:
                node = node.setdefault(p, {})
            node[leaf] = json.loads(val)
        m = parse_mission(d)
    rows = []

    def make_agent(mission, k, transport):
        agent = memory_link_agent(mission, k, transport)
        compute = agent.ctrl.compute

        def logged(obs, ref):
            out = compute(obs, ref)
            t = out.terms
            rows.append(dict(t=float(obs.t_s), k=k, pos=[float(v) for v in obs.position_m],
                             pay=None if obs.payload_position_m is None else [float(v) for v in obs.payload_position_m],
                             nb=[[float(v) for v in n.position_m] for n in obs.neighbours or []],
                             **{f: [float(v) for v in t[f]] for f in VECTORS}, **{f: float(t[f]) for f in SCALARS}))
            return out
        agent.ctrl.compute = logged
        return agent
    out = Path(args.out)
    s = fly(m, out, args.seed, make_agent=make_agent, autopilot="px4" if args.px4 else "model", px4_quiescence=args.px4)
    (out / "terms.json").write_text(json.dumps(rows))
    print(f"success {s['success']}, healthy contacts {s['collisions_healthy']}, {len(rows)} steps -> {out / 'terms.json'}")


def pull_response(args) -> None:
    rows = json.loads(Path(args.terms).read_text())
    mass = args.mass_kg
    for k in sorted({r["k"] for r in rows}):
        r = [x for x in rows if x["k"] == k and args.t_from <= x["t"] <= args.t_to]
        if len(r) < 200:
            continue
        t = np.array([x["t"] for x in r])
        z = np.array([x["pos"][2] for x in r])
        a_sp = np.array([x["acceleration_m_s2"][2] for x in r])
        m_eff = np.array([x["m_eff"] for x in r])
        pull = (m_eff - mass) * 9.81
        slow = np.empty_like(pull)
        slow[0] = pull[0]
        for i in range(1, len(t)):
            slow[i] = slow[i - 1] + min(1.0, (t[i] - t[i - 1]) / SLOW_TAU_S) * (pull[i] - slow[i - 1])
        n = max(1, int(round(0.2 / float(np.diff(t).mean()))))
        v = (z[2 * n:] - z[:-2 * n]) / (t[2 * n:] - t[:-2 * n])
        tv = t[n:-n]
        a = (v[2 * n:] - v[:-2 * n]) / (tv[2 * n:] - tv[:-2 * n])
        idx = np.searchsorted(t, tv[n:-n])
        residual = a - a_sp[idx]
        change = (slow[idx] - pull[idx]) / m_eff[idx]
        slope = float(np.linalg.lstsq(np.vstack([change, np.ones_like(change)]).T, residual, rcond=None)[0][0])
        corr = float(np.corrcoef(change, residual)[0, 1])
        print(f"robot {k}: slope {slope:5.2f}  correlation {corr:5.2f}  pull change std {np.std(slow - pull):4.2f} N")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fly")
    f.add_argument("mission")
    f.add_argument("--out", required=True)
    f.add_argument("--seed", type=int, default=None)
    f.add_argument("--px4", action="store_true", help="real PX4 (SWARMLIFT_PX4) with --px4-quiescence")
    f.add_argument("--set", action="append", default=[], help="controller field, e.g. gains.pull_change_tau_s=3")
    p = sub.add_parser("pull-response")
    p.add_argument("terms")
    p.add_argument("--from", dest="t_from", type=float, default=25.0)
    p.add_argument("--to", dest="t_to", type=float, default=90.0)
    p.add_argument("--mass-kg", type=float, default=2.6, help="the robot's own mass (controller.vehicle_mass_kg)")
    args = ap.parse_args()
    fly_logged(args) if args.cmd == "fly" else pull_response(args)


if __name__ == "__main__":
    main()
