"""Why a fault campaign's payloads are not delivered: per flight of saved runs, the miss kind, the
payload's horizontal error at the goto end and at the release, the largest excursion and how much
of it is the formation's translation, healthy robots' mid-flight fall-releases and (with the law's
terms) whether their own virtual node had gone below them first (the dive, docs/CONTROL.md
"The missed deliveries").

    # fly with the law's terms logged at 10 Hz into each run's terms.npz (the flights are unchanged)
    PYTHONPATH=. swarmlift campaign GRID --methods dissipative --repeats 20 --save-runs \\
        --run-fn tools.delivery_anatomy:fly_logged --out OUT
    PYTHONPATH=. python tools/delivery_anatomy.py OUT/runs/*
"""
from __future__ import annotations

import csv
import json
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np

VECTORS = ("spring_robot", "damping_robot", "hold", "acceleration_m_s2", "virtual_node_m", "payload_pull")
SCALARS = ("saturated",)
TARGET_TOL_M = 1e-3
HEALTHY_BEFORE_S = 38.0     # a healthy robot's fall-release before this is mid-flight (the lowering ends ~42 s)


def fly_logged(spec):
    """Campaign run function: runner.fly_run with every agent's compute() wrapped (it only reads)."""
    import swarmlift.fly as sf
    from swarmlift.campaign import runner
    rows = []

    def make_agent(mission, k, transport):
        agent = sf.memory_link_agent(mission, k, transport)
        compute, last = agent.ctrl.compute, [-1.0]

        def logged(obs, ref):
            out = compute(obs, ref)
            if obs.t_s - last[0] >= 0.0999:
                last[0] = obs.t_s
                t, pay = out.terms, obs.payload_position_m
                row = [obs.t_s, k, *obs.position_m, *(pay if pay is not None else (math.nan,) * 3), *ref.payload_ref_m]
                for f in VECTORS:
                    row += list(t[f])
                rows.append(row + [float(t[f]) for f in SCALARS])
            return out
        agent.ctrl.compute = logged
        return agent

    orig = sf.fly

    def fly(*a, **kw):
        kw.setdefault("make_agent", make_agent)
        return orig(*a, **kw)
    sf.fly = fly
    try:
        res = runner.fly_run(spec)
    finally:
        sf.fly = orig
    if spec.out_dir:
        cols = ["t", "k", "x", "y", "z", "px", "py", "pz", "prx", "pry", "prz"]
        cols += [f"{f}_{c}" for f in VECTORS for c in "xyz"] + list(SCALARS)
        np.savez_compressed(f"{spec.out_dir}/terms.npz", data=np.array(rows, float), cols=np.array(cols))
    return res


def _series(run: Path):
    T: dict = {}
    for r in csv.DictReader(open(run / "timeseries.csv")):
        T.setdefault(r["entity"], []).append(r)
    return T


def _f(v: str) -> float:
    return float(v) if v not in ("", None) else math.nan


def flight(run: Path) -> dict:
    s, m, T = json.load(open(run / "summary.json")), json.load(open(run / "mission.json")), _series(run)
    failed = {e["robot"] for e in m["events"] if e["type"] == "motor_failure"}
    pay = T["payload"]
    t = np.array([_f(r["t_s"]) for r in pay])
    err = np.array([[_f(r["x_m"]) - _f(r["ref_x_m"]), _f(r["y_m"]) - _f(r["ref_y_m"])] for r in pay])
    en = np.hypot(err[:, 0], err[:, 1])
    tgt = [g for g in m["goals"] if g["type"] == "goto"][-1]["position_m"]
    at = np.where(np.hypot([_f(r["ref_x_m"]) - tgt[0] for r in pay], [_f(r["ref_y_m"]) - tgt[1] for r in pay]) < TARGET_TOL_M)[0]
    falls = [e for e in s["events"] if e["type"] == "stack" and "falling" in e["text"]]
    healthy = [e for e in falls if e["robot"] not in failed and e["t_s"] < HEALTHY_BEFORE_S]
    rel = [e["t_s"] for e in s["events"] if e["type"] == "gripper_open"]
    t_rel = max(rel) if rel else t[-1]
    win = np.isfinite(en) & (t >= 19.0) & (t <= t_rel)
    i = int(np.where(win)[0][np.argmax(en[win])]) if win.any() else None
    form = math.nan
    if i is not None:                   # the survivors' mean offset from their slots at the largest error
        d = [[_f(r[i]["x_m"]) - _f(r[i]["ref_x_m"]), _f(r[i]["y_m"]) - _f(r[i]["ref_y_m"])]
             for e, r in T.items() if e.startswith("robot") and r[i]["mode"] == "transport" and r[i]["attached"] == "1"]
        d = [x for x in d if all(map(math.isfinite, x))]
        form = float(np.hypot(*np.mean(d, 0))) if d else math.nan
    dives = None
    if (run / "terms.npz").exists():
        z = np.load(run / "terms.npz")
        D, c = z["data"], {n: j for j, n in enumerate(z["cols"])}
        dives = 0
        for e in healthy:
            R = D[(D[:, 1] == e["robot"]) & (D[:, 0] >= e["t_s"] - 1.5) & (D[:, 0] <= e["t_s"])]
            dives += bool(np.any(R[:, c["virtual_node_m_z"]] < R[:, c["z"]]))
    kind = ("delivered" if s["delivered"] else "dropped or healthy robots let go" if s["payload_dropped"] or healthy
            else "a robot down" if s["robots_down"] else "excursion")
    fin = np.where(np.isfinite(en) & (t <= t_rel))[0]
    return dict(run=run.name, kind=kind, error_m=s["delivery_error_m"], goto_end_m=float(en[at[0]]) if len(at) else math.nan,
                release_m=float(en[fin[-1]]) if len(fin) else math.nan, max_m=float(en[i]) if i is not None else math.nan,
                max_t_s=float(t[i]) if i is not None else math.nan, formation_m=form, healthy_releases=len(healthy), dives=dives)


def main(argv: list[str]) -> None:
    rows = [flight(Path(p)) for p in argv]
    print("| run | kind | delivery error m | at goto end m | at release m | largest m (s) | formation offset m | healthy releases (dived first) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['run']} | {r['kind']} | {r['error_m']:.2f} | {r['goto_end_m']:.2f} | {r['release_m']:.2f} | "
              f"{r['max_m']:.2f} ({r['max_t_s']:.1f}) | {r['formation_m']:.2f} | {r['healthy_releases']} ({r['dives']}) |")
    kinds = Counter(r["kind"] for r in rows)
    print("\n" + ", ".join(f"{k}: {v}" for k, v in kinds.items()) + f"; {len(rows)} flights")
    hr = sum(r["healthy_releases"] for r in rows)
    dv = [r["dives"] for r in rows if r["dives"] is not None]
    print(f"healthy mid-flight fall-releases: {hr} in {sum(r['healthy_releases'] > 0 for r in rows)} flights"
          + (f"; with the own node below the robot in the 1.5 s before: {sum(dv)} (flights with terms: {len(dv)})" if dv else ""))


if __name__ == "__main__":
    main(sys.argv[1:])
