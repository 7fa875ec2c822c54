"""Contacts by phase and the inner disc's spacing of one large-disc flight (a `swarmlift fly --out
DIR`; the 10 Hz timeseries.csv and summary.json, the world's truth: a measurement, never fed to
the robots):

    python tools/disc_spacing.py DIR [DIR ...] [--inner-m 10] [--at 30 45 55]

Per flight: the verdict, healthy contacts (summary.json) and how the world's events split over the
phases of the payload reference (before the lift, lift: ref z rising, goto: ref x moving, hold),
max tilt, robots down, delivery error, min separation; the contact onsets re-counted from the
10 Hz truth by phase (a pair of robot centres closer than --contact-m that was not at the previous
sample: summary.json logs only the first 100 events; session 13's count); then at the given times, for the robots
that start within --inner-m of the payload axis and for the others: the nearest-neighbour distance
(robot centres, 3-D) median / p10, the mean radial drift of the horizontal distance to the payload
since the transport start, the heights' p10-p90 spread and the share of taut cables (> 1 N)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from swarm_metrics import load  # noqa: E402  (one reader of a flight's timeseries.csv)


def phases(t, P):
    """Times where the reference starts rising, reaches its lift altitude, starts and ends the goto."""
    z0, x0 = P["ref_z_m"][0], P["ref_x_m"][0]
    up = np.nonzero(P["ref_z_m"] > z0 + 0.01)[0]
    t_lift = t[up[0]] if len(up) else np.inf
    top = np.nonzero(P["ref_z_m"] >= P["ref_z_m"].max() - 0.01)[0]
    t_top = t[top[0]] if len(top) else np.inf
    mv = np.nonzero(np.abs(P["ref_x_m"] - x0) > 0.01)[0]
    t_go = t[mv[0]] if len(mv) else np.inf
    end = np.nonzero(np.abs(P["ref_x_m"] - P["ref_x_m"][-1]) < 0.01)[0]
    t_end = t[end[0]] if len(end) else np.inf
    return t_lift, t_top, t_go, t_end


def onsets(t, M, contact_m):
    """Times of the 10 Hz contact onsets (pairs closer than contact_m, not at the previous sample)."""
    out, prev = [], None
    for k in range(len(t)):
        X = np.stack([M["x_m"][k], M["y_m"][k], M["z_m"][k]], axis=1)
        D = np.linalg.norm(X[:, None] - X[None], axis=2)
        close = np.triu(D < contact_m, 1)
        if prev is not None:
            out += [t[k]] * int(np.sum(close & ~prev))
        prev = close
    return np.array(out)


def report(d: Path, inner_m: float, at: list[float], contact_m: float = 1.04) -> None:
    s = json.loads((d / "summary.json").read_text())
    t, M, _, P = load(d)
    t_lift, t_top, t_go, t_end = phases(t, P)
    ev = [e for e in s["events"] if e.get("type") == "collision" and e.get("contact") == "robot-robot"]
    edges = [-np.inf, t_lift, t_go, t_end, np.inf]
    counts = np.histogram([e["t_s"] for e in ev], bins=edges)[0]
    print(f"{d}: {'SUCCESS' if s['success'] else 'FAILED ' + ','.join(s['failed_criteria'])}; healthy contacts "
          f"{s['collisions_healthy']} (events logged {len(ev)}: before lift {counts[0]} / lift {counts[1]} / goto "
          f"{counts[2]} / hold {counts[3]}; lift {t_lift:.1f}-{t_top:.1f} s, goto {t_go:.1f}-{t_end:.1f} s); max tilt "
          f"{s['max_tilt_deg']:.1f} deg; down {len(s['robots_down'])}; delivered {s['delivered']} "
          f"({s['delivery_error_m']:.2f} m); min separation {s['min_separation_m']:.2f} m")
    c10 = np.histogram(onsets(t, M, contact_m), bins=edges)[0]
    print(f"  10 Hz onsets closer than {contact_m:.2f} m: {c10.sum()} (before lift {c10[0]} / lift {c10[1]} / goto "
          f"{c10[2]} / hold {c10[3]})")
    k0 = int(np.searchsorted(t, t_lift)) if np.isfinite(t_lift) else 0
    rel = np.hypot(M["x_m"] - P["x_m"][:, None], M["y_m"] - P["y_m"][:, None])
    r0 = rel[k0]
    inner = r0 < inner_m
    for ta in at:
        k = int(np.searchsorted(t, ta))
        if k >= len(t):
            continue
        X = np.stack([M["x_m"][k], M["y_m"][k], M["z_m"][k]], axis=1)
        D = np.linalg.norm(X[:, None] - X[None], axis=2)
        np.fill_diagonal(D, np.inf)
        nn = D.min(axis=1)
        parts = []
        for name, sel in (("inner", inner), ("outer", ~inner)):
            z = M["z_m"][k][sel]
            parts.append(f"{name} ({sel.sum()}): nn {np.median(nn[sel]):.2f} / p10 {np.percentile(nn[sel], 10):.2f} m, "
                         f"drift {np.mean(rel[k][sel] - r0[sel]):+.2f} m, heights p10-p90 "
                         f"{np.percentile(z, 90) - np.percentile(z, 10):.2f} m, taut {np.mean(M['tension_n'][k][sel] > 1.0):.0%}")
        print(f"  t {t[k]:.1f} s: " + "; ".join(parts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--inner-m", type=float, default=10.0)
    ap.add_argument("--at", type=float, nargs="+", default=[30.0, 45.0, 55.0])
    ap.add_argument("--contact-m", type=float, default=1.04, help="contact distance of two robot centres (2 x 0.52 m)")
    a = ap.parse_args()
    for d in a.dirs:
        report(d, a.inner_m, a.at, a.contact_m)


if __name__ == "__main__":
    main()
