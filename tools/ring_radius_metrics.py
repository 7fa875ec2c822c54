"""Per-robot ring radius and height against each robot's true cable, in a fault-campaign slice
flown with --save-runs (10 Hz timeseries.csv, mission.json with the world's true cables):

    python tools/ring_radius_metrics.py OUT [FIRST_REPEAT END_REPEAT] [-v]

From the world's truth in the report (a measurement, never fed to the robots). Window: from the
last robot's hand-over (first TRANSPORT sample) + 1 s to 38 s (the carry and the start of the
lowering), attached robots only, the failed robot left out from its motor failure on; split at the
motor failure (before / after). Per robot and window: the median horizontal distance robot -
payload centre (radius) and the median height of the robot above the payload centre; grouped by
the true cable's scale against the nominal (short < 0.87, mid, long > 1.13). Per flight: the
radius median / 5th percentile over all robots and samples, the median height spread (highest -
lowest robot per sample), healthy contacts, strict success; Wilson 95 % interval on success."""
import csv, json, math, sys
from pathlib import Path

import numpy as np

from swarmlift.report.csv_writer import read_timeseries_csv


def wilson(k, n, z=1.96):
    if n == 0:
        return (0.0, 0.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def flight(row):
    od = Path(row["out_dir"])
    s = json.loads((od / "summary.json").read_text())
    m = json.loads((od / "mission.json").read_text())
    nominal = float(m["robots"]["defaults"]["cable_length_m"])
    true_l = [float(((r.get("truth") or {}).get("cable_length_m")) or r["cable_length_m"]) for r in m["robots"]["list"]]
    ts = read_timeseries_csv(od / "timeseries.csv")
    pay = ts["payload"]
    t = np.array([float(r["t_s"]) for r in pay])
    P = np.array([[float(r[k]) for k in ("x_m", "y_m", "z_m")] for r in pay])
    robots = sorted((k for k in ts if k.startswith("robot")), key=lambda k: int(k[5:]))
    n = len(robots)
    X = np.array([[[float(r[k] or 'nan') for k in ("x_m", "y_m", "z_m")] for r in ts[k]] for k in robots]).transpose(1, 0, 2)
    A = np.array([[r["attached"] == "1" for r in ts[k]] for k in robots]).T
    M = [[r["mode"] for r in ts[k]] for k in robots]
    failed = {int(k) - 1 for k in s.get("motor_failed_robots", [])}
    tf = float(row["motor_failure_t_s"] or 'inf')
    healthy = np.ones((len(t), n), bool)
    for i in failed:
        healthy[t >= tf, i] = False
    ho = []
    for i in range(n):
        idx = [k for k, md in enumerate(M[i]) if md.lower().endswith("transport")]
        if idx:
            ho.append(t[idx[0]])
    t_ho = max(ho) if ho else float('nan')
    carry = (t >= t_ho + 1.0) & (t <= 38.0)
    sel = carry[:, None] & A & healthy
    rad = np.linalg.norm(X[:, :, :2] - P[:, None, :2], axis=2)
    hgt = X[:, :, 2] - P[:, None, 2]
    per = []
    for i in range(n):
        for name, w in (("before", t < tf), ("after", t >= tf)):
            k = sel[:, i] & w
            if k.sum() >= 5:
                per.append(dict(robot=i + 1, window=name, scale=true_l[i] / nominal, cable=true_l[i],
                                radius=float(np.median(rad[k, i])), height=float(np.median(hgt[k, i]))))
    spread = [float(np.ptp(X[k, sel[k], 2])) for k in np.nonzero(carry)[0] if sel[k].sum() >= 2]
    radii = rad[sel]
    return dict(seed=row["seed"], repeat=int(row["repeat"]), success=row["success"] == "True",
                delivered=row["delivered"] == "True", contacts=int(s.get("collisions_healthy", 0)),
                down=len(s.get("robots_down", [])), first=row["first_failure"],
                radius_med=float(np.median(radii)) if len(radii) else float('nan'),
                radius_p05=float(np.percentile(radii, 5)) if len(radii) else float('nan'),
                spread_med=float(np.median(spread)) if spread else float('nan'), per=per)


def main(d, lo=None, hi=None):
    rows = [r for r in csv.DictReader(open(Path(d) / "runs.csv")) if r["method"] == "dissipative" and r["out_dir"]]
    if lo is not None:
        rows = [r for r in rows if lo <= int(r["repeat"]) < hi]
    F = sorted((flight(r) for r in rows), key=lambda f: f["repeat"])
    k, n = sum(f["success"] for f in F), len(F)
    a, b = wilson(k, n)
    c = [f["contacts"] for f in F]
    print(f"{d}: {n} flights, strict {k}/{n} (Wilson {100*a:.1f}-{100*b:.1f} %), delivered {sum(f['delivered'] for f in F)}/{n}, "
          f"flights with a robot down {sum(f['down'] > 0 for f in F)}")
    print(f"  healthy contacts / flight median {np.median(c):.1f} (max {max(c)}, sum {sum(c)}), flights without {sum(x == 0 for x in c)}")
    for key in ("radius_med", "radius_p05", "spread_med"):
        v = np.array([f[key] for f in F])
        print(f"  {key} per flight: median {np.nanmedian(v):.2f} (min {np.nanmin(v):.2f}, max {np.nanmax(v):.2f})")
    per = [dict(p, seed=f["seed"]) for f in F for p in f["per"]]
    for name in ("before", "after"):
        for lab, lo_s, hi_s in (("short <0.87", 0, 0.87), ("mid", 0.87, 1.13), ("long >1.13", 1.13, 9)):
            g = [p for p in per if p["window"] == name and lo_s <= p["scale"] < hi_s]
            if not g:
                continue
            r = np.array([p["radius"] for p in g])
            h = np.array([p["height"] for p in g])
            print(f"  {name:6s} failure, cable {lab:11s}: {len(g):3d} robot-windows, radius median {np.median(r):.2f} "
                  f"(min {r.min():.2f}), height above payload median {np.median(h):.2f} (min {h.min():.2f}, max {h.max():.2f})")
        g = [p for p in per if p["window"] == name]
        if len(g) > 2:
            sc = np.array([p["scale"] for p in g])
            r = np.array([p["radius"] for p in g])
            print(f"  {name:6s} failure: slope of radius on cable scale {np.polyfit(sc, r, 1)[0]:+.2f} m per unit scale, "
                  f"corr {np.corrcoef(sc, r)[0, 1]:+.2f}")
    if "-v" in sys.argv:
        for f in F:
            print("   ", {kk: (round(v, 2) if isinstance(v, float) else v) for kk, v in f.items() if kk != "per"})


if __name__ == "__main__":
    args = [x for x in sys.argv[1:] if x != "-v"]
    main(args[0], *(int(x) for x in args[1:3])) if len(args) > 1 else main(args[0])
