"""Where the payload is against its reference at the end of a delivery, per campaign of saved runs:
the payload centre's horizontal offset from the stacks' payload reference (10 Hz timeseries) in
the second around the goto's end, over the lowering (median and largest; its steady part, the
mean offset vector's length, and the swing about it, rms, from the goto's end to the release) and
at the last sample before the release; the mean lowering offset projected on the failed robot's
design bearing (> 0: towards the gap); the payload's height above its reference 0.1 s before the
release. Grouped by how many robots carry at the goto's end (4 of 5: only the failed one gone).
docs/CONTROL.md "Delivery centring".

    PYTHONPATH=. python tools/delivery_offsets.py LABEL=OUT[:LO-HI][@METHOD] ...   # OUT/runs/* of swarmlift campaign --save-runs
"""
from __future__ import annotations

import csv
import glob
import json
import math
import sys
from pathlib import Path

import numpy as np

TARGET_TOL_M = 1e-3


def _f(v) -> float:
    return float(v) if v not in ("", None) else math.nan


def flight(run: Path) -> dict | None:
    s, m = json.load(open(run / "summary.json")), json.load(open(run / "mission.json"))
    T: dict = {}
    for r in csv.DictReader(open(run / "timeseries.csv")):
        T.setdefault(r["entity"], []).append(r)
    pay = T["payload"]
    t = np.array([_f(r["t_s"]) for r in pay])
    P = np.array([[_f(r[c]) for c in ("x_m", "y_m", "z_m")] for r in pay])
    R = np.array([[_f(r[c]) for c in ("ref_x_m", "ref_y_m", "ref_z_m")] for r in pay])
    tgt = [g for g in m["goals"] if g["type"] == "goto"][-1]["position_m"]
    at = np.where(np.hypot(R[:, 0] - tgt[0], R[:, 1] - tgt[1]) < TARGET_TOL_M)[0]
    if not len(at):
        return None
    t_goto = t[at[0]]
    low = np.where((t > t_goto) & (R[:, 2] <= np.nanmin(R[at[0]:, 2]) + 1e-3))[0]
    t_low = t[low[0]] if len(low) else t[-1]
    rel = [e["t_s"] for e in s["events"] if e["type"] == "gripper_open" and e["t_s"] >= t_low - 0.5]
    t_rel = min(rel) if rel else t_low
    e = P[:, :2] - R[:, :2]
    en = np.hypot(e[:, 0], e[:, 1])
    win = (t >= t_goto) & (t < t_rel) & np.isfinite(en)
    if win.sum() < 10:
        return None
    i_rel = np.where(win)[0][-1]
    mean = e[win].mean(0)
    failed = [ev["robot"] for ev in m["events"] if ev["type"] == "motor_failure"]
    n = m["robots"]["count"]
    tow = math.nan
    if failed:
        az = 2 * math.pi * (failed[0] - 1) / n
        tow = float(mean @ [math.cos(az), math.sin(az)])
    j = int(np.argmin(np.abs(t - t_goto)))
    carrying = sum(T[f"robot{k}"][j]["attached"] == "1" for k in range(1, n + 1))
    i_dz = int(np.argmin(np.abs(t - (t_rel - 0.1))))
    around = (t >= t_goto - 1) & (t <= t_goto + 1) & np.isfinite(en)
    return dict(carrying=carrying, goto_end=float(en[around].mean()), lower_med=float(np.median(en[win])),
                lower_max=float(en[win].max()), steady=float(math.hypot(*mean)),
                swing=float(np.sqrt(((e[win] - mean) ** 2).sum(1).mean())), release=float(en[i_rel]),
                toward_failed=tow, dz_release=float(P[i_dz, 2] - R[i_dz, 2]))


def _set(arg: str) -> tuple[str, list[dict]]:
    lab, rest = arg.split("=", 1)
    rest, method = (rest.split("@") + ["*"])[:2]
    d, rng = (rest.split(":") + ["0-100000"])[:2]
    lo, hi = map(int, rng.split("-"))
    runs = [Path(p) for p in glob.glob(f"{d}/runs/fault__combined__{method}__*")
            if lo <= int(p.rsplit("__", 1)[1]) <= hi and Path(p, "summary.json").exists()]
    return lab, [r for r in map(flight, runs) if r is not None]


def main(argv: list[str]) -> None:
    print("| set | robots carrying at the goto end | flights | at the goto end m | lowering median (largest) m | "
          "lowering steady / swing rms m | at the release m (p95) | towards the failed robot m (> 0) | "
          "payload above its reference 0.1 s before the release m (> 0.5 m) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for arg in argv:
        lab, rows = _set(arg)
        for name, sel in (("4", lambda r: r["carrying"] >= 4), ("<= 3", lambda r: r["carrying"] <= 3)):
            S = [r for r in rows if sel(r)]
            if not S:
                continue
            a = {k: np.array([r[k] for r in S], float) for k in S[0]}
            tw = a["toward_failed"]
            print(f"| {lab} | {name} | {len(S)} | {np.median(a['goto_end']):.2f} | {np.median(a['lower_med']):.2f} "
                  f"({np.median(a['lower_max']):.2f}) | {np.median(a['steady']):.2f} / {np.median(a['swing']):.2f} | "
                  f"{np.median(a['release']):.2f} ({np.percentile(a['release'], 95):.2f}) | "
                  f"{np.nanmedian(tw):+.2f} ({int(np.nansum(tw > 0))}/{int(np.isfinite(tw).sum())}) | "
                  f"{np.median(a['dz_release']):+.2f} ({int((a['dz_release'] > 0.5).sum())}) |")


if __name__ == "__main__":
    main(sys.argv[1:])
