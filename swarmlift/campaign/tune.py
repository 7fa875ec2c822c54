"""Tune every method with the same budget, on seeds disjoint from the evaluation seeds.

    PYTHONPATH=. python -m swarmlift.campaign.tune [--grid mission/campaigns/fig5_quick.yaml]
        [--methods dissipative_paper dissipative formation payload_leader] [--trials 4] [--flights 1]
        [--sim pointmass|full] [--duration 28] [--workers 1] [--seed 0] [--out campaigns/tuning]

Budget: every method gets the same `--trials` gain sets, each flown on the same `--flights`
tuning seeds (common random numbers), in the same simulator for the same duration. Trial 0 is
the gain set the grid's base mission flies today (its `controller.gains` / `formation_gains` /
`leader_gains` over the defaults); trials 1.. are log-uniform random draws in the method's search
box (SPACES), from a generator seeded by (--seed, method name), so a run is reproducible.

The case flown is the grid's base mission (its nominal cell: no level applied) with the method's
controller type and additions (a grid method name such as `dissipative-no_centre_integral` works).
`--sim pointmass` flies tests/pointmass.py (the outer loops on double integrators with a lagging,
hover-thrust-learning autopilot and real cables: cheap), `--sim full` the lockstep simulation a
campaign flies (swarmlift.fly.fly).

Score of a trial = mean over its flights of (median + p95 / 4) of the payload tracking error after
the transport starts; a flight whose error exceeds 5 m (or that crashes) scores 10.

Seeds: tuning seed k = grid.run_seed(grid seed, "tuning", "flight-k", 0) - a namespace no
evaluation run uses (those hash (grid seed, factor, level label, repeat)) - and every candidate
is checked against all evaluation seeds of the grid (its factors and levels, repeats up to
max(grid repeats, EVAL_REPEATS_CHECKED)); a colliding candidate is skipped. `tuning_seeds`
raises if the result were not disjoint.

Prints, and writes OUT/tuning.json: the budget, every trial's gains and score, and per method the
best gains in mission form (paste under the grid's base mission `controller`).
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from swarmlift.campaign.grid import GridError, apply_level, load_grid, parse_method, run_seed

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_GRID = ROOT / "mission" / "campaigns" / "fig5_quick.yaml"
DEFAULT_METHODS = ("dissipative_paper", "dissipative", "formation", "payload_leader")
EVAL_REPEATS_CHECKED = 100
FAIL_SCORE = 10.0
FAIL_ERROR_M = 5.0

# method's controller type -> (mission section under `controller`, {gain: (low, high)}): log-uniform boxes
SPACES = {
    "dissipative": ("gains", {"k_ij": (0.2, 20.0), "c_ij": (0.1, 12.0), "k_i": (5.0, 60.0), "c_i": (3.0, 30.0),
                              "f_c": (1.0, 12.0), "k_track": (2.0, 40.0), "c_track": (2.0, 30.0)}),
    # the paper's law has one k_ij, c_ij for every edge, j = 0 included
    "dissipative_paper": ("gains", {"k_ij": (0.2, 20.0), "c_ij": (0.1, 12.0), "k_i": (5.0, 60.0),
                                    "c_i": (3.0, 30.0), "f_c": (1.0, 12.0)}),
    "formation": ("formation_gains", {"k_c": (0.05, 2.0), "c_c": (0.02, 1.0), "k_t": (0.5, 16.0),
                                      "c_t": (0.5, 8.0)}),
    "payload_leader": ("leader_gains", {"k_p": (0.5, 16.0), "k_d": (0.5, 8.0), "k_e": (0.05, 4.0)}),
}


def evaluation_seeds(grid, repeats: int | None = None) -> set[int]:
    """Every run seed the grid's evaluation flies (all factors, levels, repeats < `repeats`)."""
    reps = max(grid.repeats, EVAL_REPEATS_CHECKED) if repeats is None else int(repeats)
    return {run_seed(grid.seed, f, lv["label"], r) for f, levels in grid.factors.items() for lv in levels
            for r in range(reps)}


def tuning_seeds(grid, flights: int) -> list[int]:
    """`flights` seeds from the "tuning" namespace, none of them an evaluation seed of `grid`."""
    taken = evaluation_seeds(grid)
    out, k = [], 0
    while len(out) < flights:
        s = run_seed(grid.seed, "tuning", f"flight-{k}", 0)
        if s not in taken and s not in out:
            out.append(s)
        k += 1
    if taken & set(out):
        raise RuntimeError("tuning seeds overlap the evaluation seeds")
    return out


def current_gains(mission_dict: dict, ctype: str) -> dict:
    """The gains of SPACES[ctype] the mission flies today (defaults < the mission's section)."""
    from mission.loader import parse_mission
    d = copy.deepcopy(mission_dict)
    d.setdefault("controller", {})["type"] = ctype
    if ctype == "dissipative_paper":
        d["controller"].pop("additions", None)
    m = parse_mission(d)
    names = SPACES[ctype][1]
    if ctype in ("dissipative", "dissipative_paper"):
        from flightstack.control.dissipative import resolve_gains
        g = resolve_gains(m, 1)
    else:
        from dataclasses import asdict
        from flightstack.control.baselines import FormationGains, LeaderGains, _mission_gains
        base = FormationGains() if ctype == "formation" else LeaderGains()
        sec = m.controller.formation_gains if ctype == "formation" else m.controller.leader_gains
        g = dict(asdict(base), **_mission_gains(sec))
    return {k: float(g[k]) for k in names}


def trial_gains(method: str, ctype: str, start: dict, trials: int, seed: int) -> list[dict]:
    """Trial 0 = `start`; the others log-uniform in SPACES[ctype], from rng(seed, method name)."""
    space = SPACES[ctype][1]
    rng = np.random.default_rng([int(seed)] + [ord(c) for c in method])
    out = [dict(start)]
    for _ in range(trials - 1):
        out.append({k: float(round(math.exp(rng.uniform(math.log(lo), math.log(hi))), 4))
                    for k, (lo, hi) in space.items()})
    return out[:trials]


def trial_mission(base: dict, ctrl: dict, gains: dict, seed: int, sim: str) -> dict:
    """The mission mapping one tuning flight flies."""
    d = apply_level(base, {"label": "tuning"}, seed)
    c = d.setdefault("controller", {})
    c["type"] = ctrl["type"]
    if ctrl["type"] == "dissipative_paper":
        c.pop("additions", None)
    if ctrl["additions"]:
        c["additions"] = dict(c.get("additions") or {}, **ctrl["additions"])
    section = SPACES[ctrl["type"]][0]
    c[section] = dict(c.get(section) or {}, **gains)
    if sim == "pointmass":
        c["transport_start_s"] = 2.0          # no take-off in the point-mass world
    return d


def fly_one(job: tuple) -> tuple:
    """(method, trial, seed) -> (method, trial, seed, median, p95, max, score, cpu_s) of one flight."""
    method, trial, seed, mission_dict, sim, duration_s = job
    from mission.loader import parse_mission
    t0 = time.process_time()
    m = parse_mission(mission_dict)
    if sim == "pointmass":
        sys.path.insert(0, str(ROOT / "tests"))
        from pointmass import PointMassSwarm
        from flightstack.control import make_controller
        from flightstack.plan import build_plan
        ctrl = [make_controller(build_plan(m, k)) for k in range(1, m.robot_count + 1)]
        rec = PointMassSwarm(m, seed=seed, controllers=ctrl).run(duration_s)
        e = np.linalg.norm(rec["payload_m"] - rec["payload_ref_m"], axis=1)[rec["t_s"] > m.controller.transport_start_s]
        e = np.where(np.isfinite(e), e, 1e3)
        med, p95, mx = float(np.median(e)), float(np.percentile(e, 95)), float(e.max())
    else:
        from swarmlift.fly import fly
        s = fly(m, out_dir=None, seed=seed, progress=False, duration_s=duration_s)
        te = s["tracking_error_m"]
        med, p95, mx = float(te["median"]), float(te["p95"]), float(te["max"])
    score = FAIL_SCORE if not (mx <= FAIL_ERROR_M) else med + p95 / 4.0
    return method, trial, seed, med, p95, mx, score, time.process_time() - t0


def run_tuning(grid_path: str | Path, methods, trials: int, flights: int, sim: str, duration_s: float,
               workers: int = 1, seed: int = 0, progress: bool = True) -> dict:
    """Fly the budget; returns the tuning.json mapping (budget, trials, best per method)."""
    if trials < 1 or flights < 1:
        raise ValueError("trials and flights must be >= 1")
    grid = load_grid(grid_path)
    seeds = tuning_seeds(grid, flights)
    plans, jobs = {}, []
    for j, entry in enumerate(methods):
        name, ctrl = parse_method(entry, f"--methods[{j}]")
        start = current_gains(grid.base_mission, ctrl["type"])
        plans[name] = {"type": ctrl["type"], "additions": ctrl["additions"],
                       "section": SPACES[ctrl["type"]][0],
                       "trials": trial_gains(name, ctrl["type"], start, trials, seed)}
        for t, g in enumerate(plans[name]["trials"]):
            for s in seeds:
                jobs.append((name, t, s, trial_mission(grid.base_mission, ctrl, g, s, sim), sim, duration_s))
    results: dict = {}
    cpu = 0.0
    t_wall = time.perf_counter()
    mapper = map if workers <= 1 else ProcessPoolExecutor(workers).map
    for name, t, s, med, p95, mx, score, c in mapper(fly_one, jobs):
        cpu += c
        results.setdefault((name, t), []).append(dict(seed=s, median_m=med, p95_m=p95, max_m=mx, score=score))
        if progress:
            print(f"# {name} trial {t} seed {s}: median {med:.3f} p95 {p95:.3f} max {mx:.3f} score {score:.3f} "
                  f"({c:.1f} s CPU)", flush=True)
    out = {"grid": str(grid_path), "budget": {"trials_per_method": trials, "flights_per_trial": flights,
                                              "sim": sim, "duration_s": duration_s, "tuning_seeds": seeds,
                                              "search_seed": seed, "flights_total": len(jobs),
                                              "cpu_s": round(cpu, 1),
                                              "wall_s": round(time.perf_counter() - t_wall, 1)},
           "seeds_disjoint_from_evaluation": not (set(seeds) & evaluation_seeds(grid)),
           "methods": {}}
    for name, p in plans.items():
        rows = []
        for t, g in enumerate(p["trials"]):
            fl = results[(name, t)]
            rows.append({"trial": t, "gains": g, "score": float(np.mean([f["score"] for f in fl])),
                         "median_m": float(np.mean([f["median_m"] for f in fl])),
                         "p95_m": float(np.mean([f["p95_m"] for f in fl])), "flights": fl})
        best = min(rows, key=lambda r: (r["score"], r["trial"]))
        out["methods"][name] = {"type": p["type"], "additions": p["additions"], "trials": rows,
                                "best": {"trial": best["trial"], "score": best["score"],
                                         "mission": {"controller": {p["section"]: best["gains"]}}}}
    return out


def format_report(res: dict) -> str:
    b = res["budget"]
    lines = [f"tuning on {res['grid']}: {b['trials_per_method']} trials x {b['flights_per_trial']} flights per method, "
             f"{b['sim']}, {b['duration_s']:g} s flights, tuning seeds {b['tuning_seeds']} "
             f"(disjoint from the evaluation seeds: {res['seeds_disjoint_from_evaluation']}); "
             f"{b['flights_total']} flights, {b['cpu_s']:.0f} s CPU, {b['wall_s']:.0f} s wall"]
    for name, r in res["methods"].items():
        lines.append(f"\n{name} ({r['type']}): trial, score, median, p95, gains")
        for row in r["trials"]:
            mark = " <- best" if row["trial"] == r["best"]["trial"] else ""
            lines.append(f"  {row['trial']:3d} {row['score']:7.3f} {row['median_m']:7.3f} {row['p95_m']:7.3f}  "
                         f"{row['gains']}{mark}")
        lines.append(f"  best: {json.dumps(r['best']['mission'])}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default=str(DEFAULT_GRID), help="evaluation grid: its base mission is tuned, "
                    "its seeds are avoided")
    ap.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS))
    ap.add_argument("--trials", type=int, default=4, help="gain sets per method (trial 0: today's)")
    ap.add_argument("--flights", type=int, default=1, help="flights (tuning seeds) per trial")
    ap.add_argument("--sim", choices=["pointmass", "full"], default="pointmass")
    ap.add_argument("--duration", type=float, default=28.0, help="simulated seconds per flight")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0, help="seed of the random gain draws")
    ap.add_argument("--out", default="campaigns/tuning", help="directory for tuning.json")
    a = ap.parse_args(argv)
    try:
        res = run_tuning(a.grid, a.methods, a.trials, a.flights, a.sim, a.duration, a.workers, a.seed)
    except (GridError, ValueError) as err:
        print(f"swarmlift tune: {err}", file=sys.stderr)
        return 2
    print(format_report(res))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "tuning.json").write_text(json.dumps(res, indent=1))
    print(f"\nwritten {out / 'tuning.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
