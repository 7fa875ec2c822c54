"""Hand-over and ring figures of a fault-campaign slice flown with --save-runs (10 Hz timeseries.csv):

    python tools/handover_ring_metrics.py OUT [FIRST_REPEAT END_REPEAT] [-v]

Per flight, from the world's truth in the report (a measurement, never fed to the robots): strict
success, delivered, healthy contacts, first failure; per robot at its hand-over (first TRANSPORT
sample): payload overshoot = the largest (payload z - its reference z) within 5 s of the first
hand-over, lift_v its fastest climb (10 Hz differences) and t_lift when it is 0.1 m up; sink = the largest drop of (z - its reference z) in the next 3 s, and the largest cable
tension in the next 4 s; from the last hand-over + 1 s to 38 s, attached healthy robots (a robot
with a failed motor from the failure on is left out): the horizontal distance robot - payload
centre (ring radius) and the altitude spread of those robots. Wilson 95 % interval on success."""
import csv, json, math, sys
from pathlib import Path
import numpy as np

from swarmlift.report.csv_writer import read_timeseries_csv

def wilson(k, n, z=1.96):
    if n == 0: return (0, 0)
    p = k / n; d = 1 + z*z/n; c = (p + z*z/(2*n)) / d; h = z*math.sqrt(p*(1-p)/n + z*z/(4*n*n)) / d
    return max(0, c-h), min(1, c+h)

def flight(row):
    od = Path(row["out_dir"])
    s = json.loads((od / "summary.json").read_text())
    ts = read_timeseries_csv(od / "timeseries.csv")
    pay = ts["payload"]
    t = np.array([float(r["t_s"]) for r in pay])
    P = np.array([[float(r[k]) for k in ("x_m", "y_m", "z_m")] for r in pay])
    robots = sorted(k for k in ts if k.startswith("robot"))
    n = len(robots)
    X = np.array([[[float(r[k] or 'nan') for k in ("x_m", "y_m", "z_m")] for r in ts[k]] for k in robots]).transpose(1, 0, 2)
    RZ = np.array([[float(r["ref_z_m"] or 'nan') for r in ts[k]] for k in robots]).T
    T = np.array([[float(r["tension_n"] or 'nan') for r in ts[k]] for k in robots]).T
    A = np.array([[r["attached"] == "1" for r in ts[k]] for k in robots]).T
    M = [[r["mode"] for r in ts[k]] for k in robots]
    failed = {int(k) - 1 for k in s.get("motor_failed_robots", [])}
    tf = float(row["motor_failure_t_s"] or 'inf')
    healthy = np.ones((len(t), n), bool)
    for i in failed: healthy[t >= tf, i] = False
    ho = []
    sinks, peaks = [], []
    for i in range(n):
        idx = [k for k, m in enumerate(M[i]) if m.lower().endswith("transport")]
        if not idx: continue
        k0 = idx[0]; ho.append(t[k0])
        w = (t >= t[k0]) & (t <= t[k0] + 3.0) & healthy[:, i]
        e = X[:, i, 2] - RZ[:, i]
        sinks.append(e[k0] - np.nanmin(e[w]))
        w4 = (t >= t[k0]) & (t <= t[k0] + 4.0)
        peaks.append(np.nanmax(T[w4, i]))
    t_ho = max(ho) if ho else float('nan')
    t_ho0 = min(ho) if ho else float('nan')
    PR = np.array([float(r["ref_z_m"] or 'nan') for r in pay])
    wo = (t >= t_ho0) & (t <= t_ho0 + 5.0)
    overshoot = float(np.nanmax(P[wo, 2] - PR[wo])) if wo.any() else float('nan')
    lift = np.nonzero(wo & (P[:, 2] > P[0, 2] + 0.1))[0]
    lift_v = float(np.nanmax(np.diff(P[wo, 2]) / np.diff(t[wo]))) if wo.sum() > 1 else float('nan')
    carry = (t >= t_ho + 1.0) & (t <= 38.0)
    sel = carry[:, None] & A & healthy
    rad = np.linalg.norm(X[:, :, :2] - P[:, None, :2], axis=2)
    radii = rad[sel]
    spread = []
    for k in np.nonzero(carry)[0]:
        z = X[k, sel[k], 2]
        if len(z) >= 2: spread.append(z.max() - z.min())
    ft = s.get("failure_times_s") or {}
    return dict(seed=row["seed"], success=row["success"] == "True", delivered=row["delivered"] == "True",
                contacts=int(s.get("collisions_healthy", 0)), first=row["first_failure"], t_ho=t_ho,
                sink_med=float(np.median(sinks)) if sinks else float('nan'), sink_max=float(np.max(sinks)) if sinks else float('nan'),
                peak_max=float(np.max(peaks)) if peaks else float('nan'),
                overshoot=overshoot, lift_v=lift_v, t_lift=float(t[lift[0]] - t_ho0) if len(lift) else float('nan'),
                radius_med=float(np.median(radii)) if len(radii) else float('nan'),
                radius_p05=float(np.percentile(radii, 5)) if len(radii) else float('nan'),
                spread_med=float(np.median(spread)) if spread else float('nan'), down=len(s.get("robots_down", [])),
                first_contact=min([v for k, v in ft.items() if 'contact' in k or 'collision' in k] or [float('nan')]) if isinstance(ft, dict) else float('nan'))

def main(d, lo=None, hi=None):
    rows = list(csv.DictReader(open(Path(d) / "runs.csv")))
    rows = [r for r in rows if r["method"] == "dissipative" and r["out_dir"]]
    if lo is not None: rows = [r for r in rows if lo <= int(r["repeat"]) < hi]
    F = [flight(r) for r in rows]
    k = sum(f["success"] for f in F); n = len(F); lo_, hi_ = wilson(k, n)
    print(f"{d}: strict {k}/{n} Wilson {100*lo_:.1f}-{100*hi_:.1f} %, delivered {sum(f['delivered'] for f in F)}/{n}, "
          f"flights with robot down {sum(f['down']>0 for f in F)}")
    c = [f["contacts"] for f in F]
    print(f"  contacts/flight median {np.median(c):.1f} mean {np.mean(c):.1f} max {max(c)}; flights w/o contact {sum(x==0 for x in c)}")
    for key in ("overshoot", "lift_v", "t_lift", "sink_med", "sink_max", "peak_max", "radius_med", "radius_p05", "spread_med", "t_ho"):
        v = np.array([f[key] for f in F]); print(f"  {key}: median {np.nanmedian(v):.2f}  (min {np.nanmin(v):.2f}, max {np.nanmax(v):.2f})")
    from collections import Counter
    print("  first failures:", Counter((f["first"] or "-").split(" ")[0] for f in F).most_common())
    if "-v" in sys.argv:
        for f in F: print("   ", {k: (round(v, 2) if isinstance(v, float) else v) for k, v in f.items()})

if __name__ == "__main__":
    a = [x for x in sys.argv[1:] if x != "-v"]
    main(a[0], *(int(x) for x in a[1:3])) if len(a) > 1 else main(a[0])
