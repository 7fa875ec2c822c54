"""What happens after a robot leaves the ring (its motors fail), from a fault-campaign slice flown
with --save-runs:

    python tools/leave_anatomy.py OUT [OUT2 ...] [--methods a,b] [--list]

Per flight with a motor failure (mission.json event: robot f, time t_f, all motors or one), from
the world's truth in the saved report (a measurement, never fed to the robots):

- the failed robot: when its cable is let go (the timeseries' `attached` column drops) and its
  stack's phase then; its cable's largest tension and the seconds it stayed taut (> TAUT_N) while
  still hooked on after t_f (a robot hanging on the payload), its descent, the closest it came
  horizontally to the payload axis while above the payload (falling through the ring);
- the payload: horizontal error against its reference and altitude just before t_f and the worst
  in the WINDOW_S after;
- the four survivors: each one's azimuth around the payload relative to the failed robot's at
  t_f (the gap is at 0) and its horizontal radius from the payload, at t_f and t_f + SAMPLE_S;
  the angular gaps between consecutive survivors (144 deg across the failed robot's slot at
  t_f); the vertical spread of their hooks; the sum of their tensions;
- contacts between healthy robots after t_f: the pair's class (both neighbours of the failed
  robot: the gap pair; one of them; neither), seconds after t_f, and the closest healthy pair.

Prints one line per flight (--list) and the distributions over flights (median, max) per
method, split into all-motor and one-motor failures.
"""
from __future__ import annotations

import argparse
import math
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from contact_anatomy import TAUT_N, Flight, _fault, _ring_neighbours, load_campaign  # noqa: E402

SAMPLE_S = (0.0, 1.0, 2.0, 4.0, 8.0)   # survivors' geometry this long after the failure
WINDOW_S = 5.0                          # payload disturbance window after the failure
DT_BINS = (0.0, 1.0, 2.0, 4.0, 8.0, math.inf)   # contacts' seconds after the failure
HOOK_BELOW_M = 0.1                      # summary's robot centre to hook (only for the layer spread)


def _k(f: Flight, t_s: float) -> int:
    return max(int(np.searchsorted(f.t_s, t_s + 1e-9, side="right")) - 1, 0)


def _wrap_deg(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def _attached(run_dir: Path, n: int) -> np.ndarray:
    """(T, N) the world's `attached` column (1 hooked on)."""
    import csv
    by_t = defaultdict(dict)
    with open(run_dir / "timeseries.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            if r["entity"].startswith("robot"):
                by_t[r["t_s"]][int(r["entity"][5:]) - 1] = int(r["attached"] or 0)
    return np.array([[row.get(i, 0) for i in range(n)] for _, row in sorted(by_t.items(), key=lambda kv: float(kv[0]))])


def analyse(f: Flight, attached: np.ndarray) -> dict | None:
    mf = _fault(f, "motor_failure")
    if not mf:
        return None
    fr, tf = int(mf["robot"]), float(mf["t_s"])
    n = f.pos_m.shape[1]
    i_f = fr - 1
    kf = _k(f, tf)
    surv = [i for i in range(n) if i != i_f]
    nbrs = _ring_neighbours(f, fr)
    T = len(f.t_s)
    after = np.arange(T) >= kf
    # the failed robot's cable
    hooked = attached[:, i_f] > 0
    rel_idx = np.nonzero(after & ~hooked)[0]
    k_rel = int(rel_idx[0]) if len(rel_idx) else T
    t_rel = float(f.t_s[k_rel]) - tf if k_rel < T else math.inf
    win_h = after & hooked
    ten = f.tension_n[:, i_f]
    taut_s = float(np.sum(win_h & (ten > TAUT_N))) * (float(np.median(np.diff(f.t_s))) if T > 1 else 0.0)
    ten_max = float(np.nanmax(ten[after][: max(1, k_rel - kf + 1)])) if after.any() else math.nan
    pay = f.payload_pos_m
    rel = f.pos_m[:, i_f, :2] - pay[:, :2]
    r_fail = np.linalg.norm(rel, axis=1)
    above = after & (f.pos_m[:, i_f, 2] > pay[:, 2])
    r_min_above = float(np.nanmin(r_fail[above])) if above.any() else math.nan
    z_f0 = float(f.pos_m[kf, i_f, 2])
    kw = _k(f, tf + WINDOW_S)
    z_drop_w = z_f0 - float(f.pos_m[kw, i_f, 2])
    mode_at_rel = f.mode[min(k_rel, T - 1)][i_f]
    # payload
    perr = np.linalg.norm(pay[:, :2] - f.payload_ref_m[:, :2], axis=1)
    pz_err = pay[:, 2] - f.payload_ref_m[:, 2]
    win = slice(kf, kw + 1)
    # survivors' geometry
    az0 = math.degrees(math.atan2(rel[kf, 1], rel[kf, 0]))
    geo = {}
    for ds in SAMPLE_S:
        k = _k(f, tf + ds)
        rr = f.pos_m[k, surv, :2] - pay[k, :2]
        az = _wrap_deg(np.degrees(np.arctan2(rr[:, 1], rr[:, 0])) - az0) % 360.0
        order = np.sort(az)
        gaps = np.diff(np.concatenate([order, order[:1] + 360.0]))
        geo[ds] = dict(az=az, radius=np.linalg.norm(rr, axis=1), gaps=gaps,
                       zspread=float(np.ptp(f.pos_m[k, surv, 2])),
                       tension_sum=float(np.nansum(f.tension_n[k, surv])),
                       slack=int(np.sum(f.tension_n[k, surv] < TAUT_N)))
    # healthy contacts after the failure
    cls, dts = Counter(), []
    for e in f.events:
        if e.get("type") != "collision":
            continue
        t, i, j = float(e["t_s"]), int(e["robot"]), int(e.get("other", 0))
        if t < tf or not j or fr in (i, j):
            continue
        c = "gap pair" if {i, j} <= nbrs else ("one neighbour" if (i in nbrs or j in nbrs) else "neither")
        cls[c] += 1
        dts.append(t - tf)
    # healthy robots that let go while the payload reference is still within 0.5 m of its top
    # (the carry and the start of the lowering, long before the planned release): a cascade
    up = f.payload_ref_m[:, 2] > np.nanmax(f.payload_ref_m[:, 2]) - 0.5
    others = []
    for i in surv:
        drop = np.nonzero(after & up & (attached[:, i] == 0))[0]
        if len(drop) and attached[kf, i] > 0:
            others.append((i + 1, float(f.t_s[drop[0]]) - tf))
    # closest healthy pair after the failure, while the payload reference is up (> 1 m)
    lifted = after & (f.payload_ref_m[:, 2] > 1.0)
    dmin = math.inf
    for a in range(len(surv)):
        for b in range(a + 1, len(surv)):
            d = np.linalg.norm(f.pos_m[:, surv[a], :2] - f.pos_m[:, surv[b], :2], axis=1)
            if lifted.any():
                dmin = min(dmin, float(np.nanmin(d[lifted])))
    return dict(key=f.key, method=f.method, robot=fr, t_s=tf, all_motors=mf.get("motor") is None,
                release_s=t_rel, release_mode=mode_at_rel, taut_hooked_s=taut_s, tension_max_n=ten_max,
                fall_5s_m=z_drop_w, fail_r_min_above_m=r_min_above,
                pay_err0_m=float(perr[kf]), pay_err_max_m=float(np.nanmax(perr[win])),
                pay_z0_m=float(pz_err[kf]), pay_z_min_m=float(np.nanmin(pz_err[win])),
                geo=geo, others_let_go=others, contacts=cls, contact_dt_s=dts, dmin_m=dmin,
                success=f.success, delivered=f.delivered, healthy=f.collisions_healthy)


def _med_max(x) -> str:
    x = [v for v in x if v is not None and math.isfinite(v)]
    if not x:
        return "-"
    return f"{float(np.median(x)):.2f} ({float(np.max(x)):.2f})"


def _med_min(x) -> str:
    x = [v for v in x if v is not None and math.isfinite(v)]
    if not x:
        return "-"
    return f"{float(np.median(x)):.2f} ({float(np.min(x)):.2f})"


def report(rows: list[dict], listing: bool) -> str:
    out = []
    for method in sorted({r["method"] for r in rows}):
        for label, sel in (("all failures", lambda r: True), ("all motors", lambda r: r["all_motors"]),
                           ("one motor", lambda r: not r["all_motors"])):
            rs = [r for r in rows if r["method"] == method and sel(r)]
            if not rs:
                continue
            cls = Counter()
            for r in rs:
                cls.update(r["contacts"])
            dts = [d for r in rs for d in r["contact_dt_s"]]
            hist = Counter()
            for d in dts:
                for lo, hi in zip(DT_BINS[:-1], DT_BINS[1:]):
                    if lo <= d < hi:
                        hist[f"{lo:g}-{hi:g} s"] += 1
            per = [sum(r["contacts"].values()) for r in rs]
            out += [f"### {method}, {label}: {len(rs)} flights", "",
                    f"- healthy contacts after the failure per flight: median {float(np.median(per)):.1f}, max {max(per)}, "
                    f"total {sum(per)}; pair: " + ", ".join(f"{k} {cls[k]}" for k in ("gap pair", "one neighbour", "neither"))
                    + "; seconds after: " + ", ".join(f"{k} {v}" for k, v in sorted(hist.items(), key=lambda kv: float(kv[0].split('-')[0]))),
                    f"- closest healthy pair after the failure (payload up), median (min): {_med_min(r['dmin_m'] for r in rs)} m",
                    f"- healthy robots that let go in the carry after the failure (a cascade): in {sum(bool(r['others_let_go']) for r in rs)} of {len(rs)} flights, "
                    f"{sum(len(r['others_let_go']) for r in rs)} robots, after (s) {_med_max([d for r in rs for _, d in r['others_let_go']])}; "
                    f"strict {sum(r['success'] for r in rs)}, delivered {sum(r['delivered'] for r in rs)}",
                    f"- failed robot: cable let go after (s) median (max) {_med_max(r['release_s'] for r in rs)}, "
                    f"never let go in {sum(not math.isfinite(r['release_s']) for r in rs)}; taut while hooked {_med_max(r['taut_hooked_s'] for r in rs)} s; "
                    f"largest tension {_med_max(r['tension_max_n'] for r in rs)} N; fell in 5 s {_med_max(r['fall_5s_m'] for r in rs)} m; "
                    f"closest to the payload axis while above it {_med_min(r['fail_r_min_above_m'] for r in rs)} m",
                    f"- payload: horizontal error at the failure {_med_max(r['pay_err0_m'] for r in rs)} m, worst in {WINDOW_S:g} s "
                    f"{_med_max(r['pay_err_max_m'] for r in rs)} m; altitude error at the failure {_med_max(r['pay_z0_m'] for r in rs)} m, "
                    f"lowest in {WINDOW_S:g} s {_med_min(r['pay_z_min_m'] for r in rs)} m", "",
                    "| after failure s | gap across the failed slot deg | smallest gap deg | largest gap deg | survivors' radius min / median m "
                    "| survivors' hook spread m | tension sum N | slack survivors |",
                    "|---|---|---|---|---|---|---|---|"]
            for ds in SAMPLE_S:
                g = [r["geo"][ds] for r in rs]
                gap_fail = []
                for x in g:
                    az = np.sort(x["az"])
                    gap_fail.append(float(az[0] + 360.0 - az[-1]))
                out.append(f"| {ds:g} | {_med_max(gap_fail)} | {_med_min([float(np.min(x['gaps'])) for x in g])} "
                           f"| {_med_max([float(np.max(x['gaps'])) for x in g])} | {_med_min([float(np.min(x['radius'])) for x in g])} / "
                           f"{_med_max([float(np.median(x['radius'])) for x in g])} | {_med_max([x['zspread'] for x in g])} "
                           f"| {_med_max([x['tension_sum'] for x in g])} | {_med_max([x['slack'] for x in g])} |")
            out.append("")
        if listing:
            out += ["| flight | robot | t_f s | motors | let go s | phase then | taut hooked s | T max N | fell 5 s m "
                    "| r min above m | pay err max m | pay z min m | contacts after (gap/one/neither) | first dt s | closest pair m | others let go (robot@s) | strict | delivered |",
                    "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
            for r in rows:
                if r["method"] != method:
                    continue
                c = r["contacts"]
                out.append(f"| {r['key']} | {r['robot']} | {r['t_s']:.1f} | {'all' if r['all_motors'] else 'one'} | {r['release_s']:.2f} "
                           f"| {r['release_mode']} | {r['taut_hooked_s']:.1f} | {r['tension_max_n']:.0f} | {r['fall_5s_m']:.2f} "
                           f"| {r['fail_r_min_above_m']:.2f} | {r['pay_err_max_m']:.2f} | {r['pay_z_min_m']:.2f} "
                           f"| {c['gap pair']}/{c['one neighbour']}/{c['neither']} | {min(r['contact_dt_s']) if r['contact_dt_s'] else math.nan:.1f} "
                           f"| {r['dmin_m']:.2f} | {' '.join(f'{k}@{d:.1f}' for k, d in r['others_let_go']) or '-'} "
                           f"| {int(r['success'])} | {int(r['delivered'])} |")
            out.append("")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="leave_anatomy", description=__doc__.split("\n\n")[0])
    ap.add_argument("out", nargs="+", type=Path)
    ap.add_argument("--methods", default=None)
    ap.add_argument("--list", action="store_true")
    a = ap.parse_args(argv)
    methods = set(a.methods.split(",")) if a.methods else None
    import csv
    rows = []
    for out in a.out:
        flights, warn = load_campaign(out, methods)
        for w in warn:
            print(f"warning: {w}", file=sys.stderr)
        dirs = {}
        with open(out / "runs.csv", newline="") as fh:
            for row in csv.DictReader(fh):
                dirs[(row["method"], row["key"])] = Path(row["out_dir"]) if row.get("out_dir") else None
        for f in flights:
            r = analyse(f, _attached(dirs[(f.method, f.key)], f.pos_m.shape[1]))
            if r is not None:
                rows.append(r)
    print(report(rows, a.list))
    return 0


if __name__ == "__main__":
    sys.exit(main())
