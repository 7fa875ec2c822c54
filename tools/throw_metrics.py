"""The payload's throw after the hand-over, per flight of a fault-campaign slice flown with
--save-runs (10 Hz timeseries.csv, the world's truth: a measurement, never fed to the robots):

    python tools/throw_metrics.py OUT [OUT2 ...]

t_ho = the first robot's first TRANSPORT sample (SlotTakeoff's hand-over to the law). Per flight:
vz_peak = the payload's largest vertical speed 0-3 s after t_ho, excess = that minus the largest
vertical speed of the stacks' median payload reference in the same window (the reference climbs
at up to max_speed_m_s itself), overshoot = the largest payload z - reference z 0-5 s after t_ho,
peak_ho = the largest single-cable tension 0-4 s after t_ho, peak = the same over the flight,
snatches = samples 0-5 s after t_ho with a cable above 60 N that was below 1 N within the
previous 0.3 s (slack, then snatched). Then medians and maxima over the flights."""
import csv, json, sys
from pathlib import Path

import numpy as np

from swarmlift.report.csv_writer import read_timeseries_csv

SNATCH_N, SLACK_N, SNATCH_WINDOW_S = 60.0, 1.0, 0.3


def flight(out_dir: Path) -> dict:
    ts = read_timeseries_csv(out_dir / "timeseries.csv")
    pay = ts["payload"]
    t = np.array([float(r["t_s"]) for r in pay])
    z = np.array([float(r["z_m"]) for r in pay])
    vz = np.array([float(r["vz_m_s"]) for r in pay])
    rz = np.array([float(r["ref_z_m"] or "nan") for r in pay])
    robots = sorted(k for k in ts if k.startswith("robot"))
    T = np.array([[float(r["tension_n"] or "nan") for r in ts[k]] for k in robots]).T
    ho = [t[[m.lower().endswith("transport") for m in (r["mode"] for r in ts[k])].index(True)]
          for k in robots if any(r["mode"].lower().endswith("transport") for r in ts[k])]
    t_ho = min(ho)
    w3, w4, w5 = ((t >= t_ho) & (t <= t_ho + s) for s in (3.0, 4.0, 5.0))
    rvz = np.gradient(rz, t)
    dt = float(np.median(np.diff(t)))
    back = max(1, int(round(SNATCH_WINDOW_S / dt)))
    snatches = 0
    for k in np.nonzero(w5)[0]:
        lo = max(0, k - back)
        snatches += int(np.sum((T[k] > SNATCH_N) & (np.nanmin(T[lo:k + 1], axis=0) < SLACK_N)))
    s = json.loads((out_dir / "summary.json").read_text())
    return dict(t_ho=t_ho, vz_peak=float(vz[w3].max()), excess=float(vz[w3].max() - np.nanmax(rvz[w3])),
                overshoot=float(np.nanmax((z - rz)[w5])), peak_ho=float(np.nanmax(T[w4])), peak=float(np.nanmax(T)),
                snatches=snatches, contacts=int(s.get("collisions_healthy", 0)))


def main(dirs) -> None:
    for d in dirs:
        rows = [r for r in csv.DictReader(open(Path(d) / "runs.csv")) if r["out_dir"]]
        F = [flight(Path(r["out_dir"])) for r in rows]
        print(f"{d}: {len(F)} flights")
        for key in ("vz_peak", "excess", "overshoot", "peak_ho", "peak", "snatches", "t_ho"):
            v = np.array([f[key] for f in F], dtype=float)
            print(f"  {key}: median {np.median(v):.2f}  min {v.min():.2f}  max {v.max():.2f}  sum {v.sum():.0f}")
        if "-v" in sys.argv:
            for r, f in zip(rows, F):
                print("   ", r["repeat"], {k: round(v, 2) for k, v in f.items()})


if __name__ == "__main__":
    main([a for a in sys.argv[1:] if a != "-v"])
