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

VECTORS = ("spring_nodes", "damping_nodes", "friction", "separation", "bearing", "ring_radius", "spring_robot",
           "damping_robot", "tension_ff", "hold", "acceleration_m_s2", "virtual_node_m")
FORCES = ("spring_nodes", "damping_nodes", "friction", "separation", "bearing", "ring_radius", "spring_robot",
          "damping_robot", "tension_ff", "hold")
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
    every = max(1, int(args.every))
    count = {}

    def make_agent(mission, k, transport):
        agent = memory_link_agent(mission, k, transport)
        compute = agent.ctrl.compute

        def logged(obs, ref):
            out = compute(obs, ref)
            count[k] = count.get(k, 0) + 1
            if (count[k] - 1) % every:
                return out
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


def radial(args) -> None:
    """Per start-radius band (each robot's horizontal distance to its perceived payload at its
    first logged row), in the window: the mean radial (outward +) component of each force term (N)
    about the perceived payload, the mean radial drift since that first row, the hook height over
    the perceived payload, and the cable tension."""
    rows = json.loads(Path(args.terms).read_text())
    first, by = {}, {}
    for x in rows:
        if x["pay"] is None:
            continue
        d = np.subtract(x["pos"][:2], x["pay"][:2])
        rr = float(np.hypot(*d))
        first.setdefault(x["k"], rr)
        if not (args.t_from <= x["t"] <= args.t_to) or rr < 1e-3:
            continue
        u = d / rr
        band = int(np.searchsorted(args.bands, first[x["k"]], side="right")) - 1
        rec = by.setdefault(band, {f: [] for f in FORCES + ("drift", "dz", "tension", "yield")})
        for f in FORCES:
            rec[f].append(float(np.dot(x[f][:2], u)))
        rec["drift"].append(rr - first[x["k"]])
        rec["dz"].append(x["pos"][2] - x["pay"][2])
        rec["tension"].append(x["tension_n"])
        rec["yield"].append(x["yield_m"])
    cols = FORCES + ("drift", "dz", "tension", "yield")
    print("band m      n  " + " ".join(f"{c[:10]:>10}" for c in cols))
    for b in sorted(by):
        rec = by[b]
        lo, hi = args.bands[b], args.bands[min(b + 1, len(args.bands) - 1)]
        print(f"{lo:4.0f}-{hi:<4.0f} {len(rec['drift']):6d}  " + " ".join(f"{np.mean(rec[c]):10.3f}" for c in cols))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fly")
    f.add_argument("mission")
    f.add_argument("--out", required=True)
    f.add_argument("--seed", type=int, default=None)
    f.add_argument("--px4", action="store_true", help="real PX4 (SWARMLIFT_PX4) with --px4-quiescence")
    f.add_argument("--set", action="append", default=[], help="controller field, e.g. gains.pull_change_tau_s=3")
    f.add_argument("--every", type=int, default=1, help="log every N-th control step of each robot (1: all)")
    r = sub.add_parser("radial")
    r.add_argument("terms")
    r.add_argument("--from", dest="t_from", type=float, default=25.0)
    r.add_argument("--to", dest="t_to", type=float, default=90.0)
    r.add_argument("--bands", type=float, nargs="+", default=[0.0, 4.0, 7.0, 10.0, 14.0, 100.0],
                   help="start-radius band edges (m, horizontal distance to the perceived payload at the first row)")
    p = sub.add_parser("pull-response")
    p.add_argument("terms")
    p.add_argument("--from", dest="t_from", type=float, default=25.0)
    p.add_argument("--to", dest="t_to", type=float, default=90.0)
    p.add_argument("--mass-kg", type=float, default=2.6, help="the robot's own mass (controller.vehicle_mass_kg)")
    args = ap.parse_args()
    {"fly": fly_logged, "pull-response": pull_response, "radial": radial}[args.cmd](args)


if __name__ == "__main__":
    main()
