"""Why healthy robots let go mid-flight in a fault campaign (docs/CONTROL.md "Healthy robots that
let go"): per healthy fall-release (a "own vehicle falling" event on a robot without a motor
failure, before HEALTHY_BEFORE_S), from each saved run's 10 Hz truth (a measurement, never fed to
the robots): the largest cable tension and the fastest climb of that robot in the SNATCH_WINDOW_S
before it let go (a snatch: the robot climbing fast into its cable, which then jerks it), its hook
height over the payload then, whether it came before or after the flight's motor failure and the
previous let-go, and whether the robot had its own link lost before; per failed robot, how long
after its motor failure its gripper opened.

    swarmlift campaign GRID --methods dissipative --repeats 20 --save-runs --out OUT
    PYTHONPATH=. python tools/fall_anatomy.py OUT/runs/*
"""
from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

HEALTHY_BEFORE_S = 38.0     # a fall-release before this is mid-flight (the lowering ends ~42 s)
SNATCH_WINDOW_S = 1.5
SNATCH_N = 80.0             # a cable sample above this: a snatch (the planned share is ~10 N)
FAST_CLIMB_M_S = 1.5        # ... reached climbing faster than this (the reference climbs at <= 1 m/s)


def _f(v: str) -> float:
    return float(v) if v not in ("", None) else math.nan


def flight(run: Path) -> dict:
    s, m = json.load(open(run / "summary.json")), json.load(open(run / "mission.json"))
    failed = {e["robot"]: e["t_s"] for e in m["events"] if e["type"] == "motor_failure"}
    lost = {e["robot"]: (e["t_s"], e["t_s"] + e["duration_s"]) for e in m["events"] if e["type"] == "link_loss"}
    falls = [e for e in s["events"] if e["type"] == "stack" and "falling" in e["text"]]
    T: dict = {}
    for r in csv.DictReader(open(run / "timeseries.csv")):
        T.setdefault(r["entity"], []).append(r)
    pz = np.array([_f(r["z_m"]) for r in T["payload"]])
    rel = {}
    for k, tf in failed.items():
        g = [e["t_s"] for e in s["events"] if e["type"] == "gripper_open" and e["robot"] == k and e["t_s"] >= tf]
        rel[k] = g[0] - tf if g else math.nan
    healthy = []
    for n, e in enumerate(falls):
        k, t_rel = e["robot"], e["t_s"]
        if k in failed or t_rel >= HEALTHY_BEFORE_S:
            continue
        R = T[f"robot{k}"]
        t = np.array([_f(r["t_s"]) for r in R])
        w = (t >= t_rel - SNATCH_WINDOW_S) & (t <= t_rel)
        i0 = int(np.argmax(w))
        ten = np.array([_f(r["tension_n"]) for r in R])[w]
        vz = np.array([_f(r["vz_m_s"]) for r in R])[w]
        mf = [tf for tf in failed.values() if tf < t_rel]
        prev = [x["t_s"] for x in falls[:n]]
        healthy.append(dict(robot=k, t_s=t_rel, max_tension_n=float(np.nanmax(ten)), max_climb_m_s=float(np.nanmax(vz)),
                            hook_over_payload_m=_f(R[i0]["z_m"]) - float(pz[i0]),
                            after_failure_s=(t_rel - mf[0]) if mf else math.nan,
                            after_previous_s=(t_rel - prev[-1]) if prev else math.nan,
                            own_link_lost_before=k in lost and lost[k][0] < t_rel))
    return dict(run=run.name, healthy=healthy, failed_release_s=rel)


def main(argv: list[str]) -> None:
    rows = [flight(Path(p)) for p in argv]
    print("| run | robot | let go at s | largest cable N (1.5 s before) | fastest climb m/s | hook over payload m | after the motor failure s | after the previous let-go s | own link lost before |")
    print("|---|---|---|---|---|---|---|---|---|")
    H = [h for r in rows for h in r["healthy"]]
    for r in rows:
        for h in r["healthy"]:
            print(f"| {r['run'].split('__')[-1]} | {h['robot']} | {h['t_s']:.2f} | {h['max_tension_n']:.0f} | {h['max_climb_m_s']:.2f} | "
                  f"{h['hook_over_payload_m']:.2f} | {h['after_failure_s']:.1f} | {h['after_previous_s']:.1f} | {'yes' if h['own_link_lost_before'] else ''} |")
    snatch = [h for h in H if h["max_tension_n"] > SNATCH_N and h["max_climb_m_s"] > FAST_CLIMB_M_S]
    first = [h for h in H if not h["after_previous_s"] == h["after_previous_s"]]
    print(f"\nhealthy mid-flight fall-releases: {len(H)} in {sum(bool(r['healthy']) for r in rows)} of {len(rows)} flights; "
          f"after a snatch (> {SNATCH_N:.0f} N while climbing > {FAST_CLIMB_M_S} m/s in the {SNATCH_WINDOW_S} s before): {len(snatch)}; "
          f"the first of their flight: {len(first)} (before the motor failure: {sum(1 for h in first if h['after_failure_s'] != h['after_failure_s'])})")
    d = sorted(x for r in rows for x in r["failed_release_s"].values() if x == x)
    never = sum(1 for r in rows for x in r["failed_release_s"].values() if x != x)
    if d:
        print(f"failed robots' gripper open after the motor failure: median {d[len(d) // 2]:.2f} s, max {d[-1]:.2f} s "
              f"({len(d)} robots; never: {never})")


if __name__ == "__main__":
    main(sys.argv[1:])
