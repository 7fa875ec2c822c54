"""Lift-off, reference spread and contacts of one large-swarm flight (a `swarmlift fly --out DIR`
directory; 10 Hz timeseries.csv and summary.json, the world's truth: a measurement, never fed to
the robots):

    python tools/swarm_metrics.py DIR [--detail]

- hand-over: the first and last robot's first TRANSPORT sample; lift-off: the payload 3 cm up.
- the payload's fastest climb, largest height above the stacks' median reference and the
  largest single cable, 0-5 s after the first hand-over, and over the flight.
- reference spread: how far each robot's own reference runs behind or ahead of the stacks' median
  (the paced lift re-times each robot's reference on its own perceived lift-off), read off the
  reference's x during the carry (`--spread-at T0 T1`: offset at T0, before the goto; spread at T1).
- rings: by start radius (quintiles), the mean / min / max change of the horizontal distance to
  the payload and the share of taut cables (> 1 N), at the given times (`--rings-at T ...`).
- contacts: from summary.json's `events` (the first 100 are logged): times, each robot's start
  radius, and with --detail per contact both robots' radius now, height and cable tension."""
from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np


def load(d: Path):
    rows = list(csv.DictReader(open(d / "timeseries.csv", newline="")))
    pay = [r for r in rows if r["entity"] == "payload"]
    names = sorted({r["entity"] for r in rows if r["entity"] != "payload"}, key=lambda k: int(k[5:]))
    col = {k: i for i, k in enumerate(names)}
    t = np.array([float(r["t_s"]) for r in pay])
    shape = (len(t), len(names))
    M = {c: np.full(shape, np.nan) for c in ("x_m", "y_m", "z_m", "ref_x_m", "tension_n")}
    transport = np.zeros(shape, dtype=bool)
    k, last = -1, None
    for r in rows:
        if r["entity"] == "payload":
            continue
        if r["t_s"] != last:
            k, last = k + 1, r["t_s"]
        i = col[r["entity"]]
        for c in M:
            if r[c] != "":
                M[c][k, i] = float(r[c])
        transport[k, i] = r["mode"].lower().endswith("transport")
    P = {c: np.array([float(r[c]) if r[c] != "" else np.nan for r in pay])
         for c in ("x_m", "y_m", "z_m", "vz_m_s", "ref_x_m", "ref_z_m")}
    return t, M, transport, P


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--detail", action="store_true")
    ap.add_argument("--spread-at", nargs=2, type=float, metavar=("T0", "T1"))
    ap.add_argument("--rings-at", nargs="*", type=float, default=[])
    a = ap.parse_args()
    s = json.loads((a.dir / "summary.json").read_text())
    t, M, transport, P = load(a.dir)
    X, Y, Z, T = M["x_m"], M["y_m"], M["z_m"], M["tension_n"]
    n = X.shape[1]
    r0 = np.hypot(X[0], Y[0])
    z, vz, rz = P["z_m"], P["vz_m_s"], P["ref_z_m"]
    first = [t[np.argmax(transport[:, i])] for i in range(n) if transport[:, i].any()]
    t_ho = min(first)
    lift = int(np.argmax(z > z[0] + 0.03))
    print(f"{a.dir}: {n} robots, {'SUCCESS' if s['success'] else 'FAILED'} {s['failed_criteria']}")
    print(f"  delivered {s['delivered']} ({s['delivery_error_m']:.2f} m), max tilt {s['max_tilt_deg']:.1f} deg, "
          f"robots down {s['robots_down']}, contacts {s['collisions']} (healthy {s['collisions_healthy']}), "
          f"min separation {s['min_separation_m']:.2f} m, payload max {s['max_payload_altitude_m']:.2f} m, "
          f"worst robot saturated {s['thrust_saturated_fraction']:.3f}, carry tracking median / p95 "
          f"{s['tracking_error_carry_m']['median']:.2f} / {s['tracking_error_carry_m']['p95']:.2f} m")
    print(f"  hand-over {t_ho:.1f}-{max(first):.1f} s, payload off the ground {t[lift]:.1f} s")
    w = (t >= t_ho) & (t <= t_ho + 5.0)
    print(f"  0-5 s after the first hand-over: fastest climb {vz[w].max():.2f} m/s, largest height above the "
          f"reference {np.nanmax((z - rz)[w]):.2f} m, largest cable {np.nanmax(T[w]):.1f} N; "
          f"flight: {np.nanmax(z - rz):.2f} m, {np.nanmax(T):.1f} N")
    if a.spread_at:
        k0, k1 = (int(np.argmin(abs(t - x))) for x in a.spread_at)
        ok = np.isfinite(P["ref_x_m"])
        own = X[0] * 0 + (M["ref_x_m"][k1] - M["ref_x_m"][k0])      # each robot's reference travel
        t_own = np.interp(own, P["ref_x_m"][ok] - P["ref_x_m"][k0], t[ok])
        lag = t[k1] - t_own
        print(f"  reference behind the median at {t[k1]:.1f} s, s (min / p10 / median / p90 / max): "
              f"{' / '.join(f'{v:+.2f}' for v in np.percentile(lag, [0, 10, 50, 90, 100]))}")
    edges = np.percentile(r0, [0, 20, 40, 60, 80, 100])
    for tq in a.rings_at:
        k = int(np.argmin(abs(t - tq)))
        r = np.hypot(X[k] - P["x_m"][k], Y[k] - P["y_m"][k])
        print(f"  t {t[k]:.1f} s, payload z {z[k]:.2f} m: by start radius, change of radius mean (min, max), taut share")
        for lo, hi in zip(edges[:-1], edges[1:]):
            m = (r0 >= lo) & (r0 <= hi)
            dr = r[m] - r0[m]
            print(f"    {lo:5.1f}-{hi:5.1f} m: {dr.mean():+.2f} ({dr.min():+.2f}, {dr.max():+.2f}) m, taut {np.mean(T[k, m] > 1.0):.2f}")
    ev = [e for e in s["events"] if e["type"] == "collision"]
    if not ev:
        return
    tc = np.array([e["t_s"] for e in ev])
    rr = np.array([[r0[e["robot"] - 1], r0[e["other"] - 1]] for e in ev if isinstance(e.get("other"), int)])
    print(f"  contacts logged {len(ev)} (kinds {sorted({e['contact'] for e in ev})}): first {tc.min():.2f} s, "
          f"quartiles {' / '.join(f'{v:.1f}' for v in np.percentile(tc, [25, 50, 75]))} s; start radius of the robots "
          f"median {np.median(rr):.1f} m (disc {r0.max():.1f} m)")
    if a.detail:
        print("    t s, robots, start radius m, radius now m, height m, cable N, distance m")
        for e in ev:
            if not isinstance(e.get("other"), int):
                continue
            i, j = e["robot"] - 1, e["other"] - 1
            k = int(np.argmin(abs(t - e["t_s"])))
            px, py = P["x_m"][k], P["y_m"][k]
            ri, rj = np.hypot(X[k, i] - px, Y[k, i] - py), np.hypot(X[k, j] - px, Y[k, j] - py)
            dd = np.linalg.norm([X[k, i] - X[k, j], Y[k, i] - Y[k, j], Z[k, i] - Z[k, j]])
            print(f"    {e['t_s']:6.2f} {i + 1}-{j + 1} {r0[i]:.1f}/{r0[j]:.1f} {ri:.1f}/{rj:.1f} "
                  f"{Z[k, i]:.1f}/{Z[k, j]:.1f} {T[k, i]:.1f}/{T[k, j]:.1f} {dd:.2f}")


if __name__ == "__main__":
    main()
