"""Gain sweep for the two baselines in the point-mass swarm (tests/pointmass.py): the nominal
Fig. 5 case (10 robots, 5 kg, 2.02 m cables, 8 m perception), a few seeds, every gain set on a
grid; prints the table sorted by score and the best set per baseline. This is how the defaults
in flightstack/control/baselines.py were chosen (docs/BASELINES.md quotes the output).

    PYTHONPATH=. python -m swarmlift.campaign.tune [--seeds 2] [--duration 28] [--workers 2]

Score of a gain set = mean over seeds of the flight's median payload tracking error, plus its
95th percentile / 4 (penalises lag and swinging during the move); a flight whose error ever
exceeds 5 m counts as 10 m. Only the nominal case is used: the baselines are tuned where they
are at their best, and the other factors then test them as designed.
"""
from __future__ import annotations

import argparse
import copy
import itertools
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def _nominal_mission(duration_s: float):
    from mission.loader import parse_mission
    from swarmlift.campaign.grid import load_grid
    g = load_grid(ROOT / "mission/campaigns/fig5.yaml")
    d = copy.deepcopy(g.base_mission)
    d["controller"]["transport_start_s"] = 2.0      # no take-off in the point-mass world
    d["duration_s"] = duration_s
    return d, parse_mission


def flight_error(method: str, gains: dict, seed: int, duration_s: float, mission_overrides: dict | None = None):
    """(median, p95, max) payload tracking error of one point-mass flight, from t = 2 s."""
    sys.path.insert(0, str(ROOT / "tests"))
    from pointmass import PointMassSwarm
    from flightstack.control.baselines import FormationController, PayloadLeaderController
    from flightstack.control.dissipative import DissipativeController
    from flightstack.plan import build_plan
    d, parse = _nominal_mission(duration_s)
    for k, v in (mission_overrides or {}).items():
        d[k] = v
    d["controller"]["type"] = method
    m = parse(d)
    cls = {"formation": FormationController, "payload_leader": PayloadLeaderController,
           "dissipative": DissipativeController}[method]
    plans = [build_plan(m, k) for k in range(1, m.robot_count + 1)]     # each from its robot's view
    ctrl = [cls(p.mission, p.robot, p.design, **gains) for p in plans]
    rec = PointMassSwarm(m, seed=seed, controllers=ctrl).run(duration_s)
    e = np.linalg.norm(rec["payload_m"] - rec["payload_ref_m"], axis=1)[rec["t_s"] > 2.0]
    e = np.where(np.isfinite(e), e, 1e3)
    return float(np.median(e)), float(np.percentile(e, 95)), float(e.max())


def _job(args):
    method, gains, seed, dur = args
    return method, tuple(sorted(gains.items())), seed, flight_error(method, gains, seed, dur)


REAL_CANDIDATES = {
    "formation": [dict(k_t=8.0, c_t=3.96, k_c=0.5, c_c=0.25), dict(k_t=4.0, c_t=2.8, k_c=0.5, c_c=0.25),
                  dict(k_t=2.0, c_t=2.0, k_c=0.5, c_c=0.25)],
    "payload_leader": [dict(k_p=8.0, k_d=3.96, k_e=2.0), dict(k_p=4.0, k_d=2.8, k_e=2.0),
                       dict(k_p=2.0, k_d=2.0, k_e=1.0)],
}


def real_flight_error(args):
    """The same nominal case flown in the full lockstep simulation (PyBullet + PX4-like
    autopilot + MAVLink + agents) with the baseline's gain defaults replaced by `gains`."""
    method, gains, seed, duration_s = args
    from dataclasses import replace as _replace
    from flightstack.control import baselines
    from swarmlift.fly import fly
    if method == "formation":
        base = baselines.FormationGains
        baselines.FormationGains = lambda: _replace(base(), **gains)
    else:
        base = baselines.LeaderGains
        baselines.LeaderGains = lambda: _replace(base(), **gains)
    d, parse = _nominal_mission(duration_s)
    d["controller"]["transport_start_s"] = 9.0
    d["controller"]["type"] = method
    s = fly(parse(d), seed=seed, duration_s=duration_s)
    te = s["tracking_error_m"]
    return method, gains, seed, te["median"], te["p95"], te["max"], s["collisions"]


def gain_sets() -> dict[str, list[dict]]:
    form, lead = [], []
    for k, zeta, kc in itertools.product([1.0, 2.0, 4.0, 8.0], [0.7, 1.0, 1.4], [0.0, 0.25, 0.5]):
        form.append(dict(k_t=k, c_t=round(2 * zeta * np.sqrt(k), 3), k_c=kc, c_c=0.5 * kc))
    for k, zeta, ke in itertools.product([1.0, 2.0, 4.0, 8.0], [0.7, 1.0, 1.4], [0.0, 0.5, 1.0, 2.0]):
        lead.append(dict(k_p=k, k_d=round(2 * zeta * np.sqrt(k), 3), k_e=ke))
    return {"formation": form, "payload_leader": lead}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--duration", type=float, default=28.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--method", choices=["formation", "payload_leader"], default=None)
    ap.add_argument("--real", action="store_true", help="fly REAL_CANDIDATES in the full simulation")
    a = ap.parse_args(argv)
    if a.real:
        jobs = [(m, g, s, a.duration) for m, gs in REAL_CANDIDATES.items() if a.method in (None, m)
                for g in gs for s in range(a.seeds)]
        with ProcessPoolExecutor(a.workers) as ex:
            for method, g, seed, med, p95, mx, col in ex.map(real_flight_error, jobs):
                print(f"real {method} seed {seed} {g}: median {med:.3f} p95 {p95:.3f} max {mx:.3f} "
                      f"score {med + p95 / 4:.3f} collisions {col}", flush=True)
        return 0
    sets = gain_sets()
    jobs = [(m, g, s, a.duration) for m, gs in sets.items() if a.method in (None, m)
            for g in gs for s in range(a.seeds)]
    res: dict = {}
    with ProcessPoolExecutor(a.workers) as ex:
        for method, key, seed, (med, p95, mx) in ex.map(_job, jobs):
            score = 10.0 if mx > 5.0 else med + p95 / 4
            res.setdefault((method, key), []).append((score, med, p95))
            print(f"# {method} seed {seed} {dict(key)}: median {med:.3f} p95 {p95:.3f} max {mx:.3f}", flush=True)
    for method in sets:
        rows = sorted(((np.mean([r[0] for r in v]), np.mean([r[1] for r in v]), np.mean([r[2] for r in v]), k)
                       for (m, k), v in res.items() if m == method))
        if not rows:
            continue
        print(f"\n{method}: {len(rows)} gain sets x {a.seeds} seeds, best first (score, median, p95, gains)")
        for sc, med, p95, k in rows[:10]:
            print(f"  {sc:7.3f} {med:7.3f} {p95:7.3f}  {dict(k)}")
        print(f"  ... worst: {rows[-1][0]:.3f} {dict(rows[-1][3])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
