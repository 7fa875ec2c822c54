"""Did the robots of a contact see each other before it? Re-fly saved campaign runs and ask.

    PYTHONPATH=. python tools/contact_visibility.py GRID OUT [OUT2 ...] --refly REFLY [--keys K1,K2] [--window 2.0] [--json FILE]

OUT is a campaign directory of GRID flown with --save-runs (runs.csv, each run's summary.json). Each run's mission is flown again in lockstep (`swarmlift.fly.fly`, the mission's
seed; its report goes to REFLY/<key>) with two read-only taps: the world's truth (robot
positions and attitudes, every control tick) and each robot's perception output (its confirmed
neighbour tracks, every update). The run is rebuilt from the campaign's GRID (as the
campaign's `runner.fly_run` builds it), not from the saved mission.json (run folders written
before `Mission.resolved_json` parse back without the radio links, docs/CAMPAIGN.md). The re-flown
flight's own contacts are analysed; its contact count is printed next to the saved one. For every contact between healthy robots
that tools/contact_anatomy.py classifies (its phase and healthy flag), over the WINDOW seconds
before the onset (up to LOOKBACK 0.1 s before it):

- tracked: the share of the robot's perception updates with a track within TRACK_MATCH_M of the
  other robot's true position (it saw the other; both directions, "i->j" and "j->i");
- in view: the share of truth ticks with the other robot inside the robot's LiDAR field of view
  (range and vertical FOV) for the mission's sensor and for candidate sensors (SENSORS below: a
  wider spinning LiDAR, or the same sensor on a levelled mount, whose FOV is in the local-level
  frame instead of the body frame);
- at the onset minus 0.2 s: both robots' tilts, the other's elevation in each body frame, the
  vertical offset and horizontal separation.

A measurement of the world's truth for the report, never fed to a robot.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import contact_anatomy as ca  # noqa: E402  (the sibling tool: phases, healthy flag)

TRACK_MATCH_M = 0.5
LOOKBACK_S = 0.1
# name -> (elevation from, to in degrees, frame): "body" = the FOV tilts with the robot (a fixed
# mount); "level" = the FOV is about the horizon (a levelled / gimballed mount).
SENSORS = {
    "mid360 (mission)": (None, None, "body"),
    "mid360 levelled": (None, None, "level"),
    "+-15 body (VLP-16)": (-15.0, 15.0, "body"),
    "+-22.5 body (OS1)": (-22.5, 22.5, "body"),
    "+-45 body (OS0)": (-45.0, 45.0, "body"),
}


def _quat_z_axis(q: np.ndarray) -> np.ndarray:
    """(..., 4) x, y, z, w -> (..., 3) the body z axis in ENU (the world's own rotation)."""
    from sim.world import quat_to_rot
    flat = np.asarray(q, dtype=float).reshape(-1, 4)
    flat = flat / np.linalg.norm(flat, axis=1, keepdims=True)
    return quat_to_rot(flat)[:, :, 2].reshape(np.shape(q)[:-1] + (3,))


def fly_tapped(spec, out_dir: Path):
    """Fly the campaign run `spec` as the campaign does (`runner.fly_run`: its mission, seed and
    duration), its report to out_dir; returns (mission, summary, truth dict of arrays,
    perception dict k -> [(t, tracks)])."""
    from sim.swarm import SimulatedSwarm
    from swarmlift.campaign.grid import build_mission
    from swarmlift.fly import fly, memory_link_agent
    m = build_mission(spec)
    t_list, pos_list, quat_list = [], [], []
    seen = defaultdict(list)            # robot k -> [(t, (M, 3) track positions)]

    def make_swarm(mission, seed, *, gui=False):
        sw = SimulatedSwarm.lockstep(mission, seed, gui=gui)
        begin = sw.begin_tick

        def tapped(tell):
            tk = begin(tell)
            t_list.append(float(tk.t_s))
            pos_list.append(np.array(tk.truth.robot_pos_m, dtype=float))
            quat_list.append(np.array(tk.truth.robot_quat_xyzw, dtype=float))
            return tk
        sw.begin_tick = tapped
        return sw

    def make_agent(mission, k, transport):
        agent = memory_link_agent(mission, k, transport)
        update = agent.perception.update

        def tapped(frame, pos, vel, t_s=None):
            out = update(frame, pos, vel, t_s=t_s)
            t = float(frame.t_s) if frame is not None else float(t_s)
            seen[k].append((t, np.array([n.position_m for n in out.neighbours], dtype=float).reshape(-1, 3)))
            return out
        agent.perception.update = tapped
        return agent

    s = fly(m, out_dir, spec.seed, make_swarm=make_swarm, make_agent=make_agent, duration_s=spec.duration_s)
    truth = dict(t_s=np.array(t_list), pos_m=np.array(pos_list), quat=np.array(quat_list))
    return m, s, truth, seen


def in_view(rel: np.ndarray, body_z: np.ndarray, lo_deg: float, hi_deg: float, frame: str,
            range_m: float, min_range_m: float = 0.1) -> np.ndarray:
    """(T,) whether the other robot (rel = other - own, (T, 3)) is inside the FOV."""
    d = np.linalg.norm(rel, axis=-1)
    axis = body_z if frame == "body" else np.broadcast_to(np.array([0.0, 0.0, 1.0]), rel.shape)
    s = np.einsum("ti,ti->t", rel, axis) / np.maximum(d, 1e-9)
    return (d >= min_range_m) & (d <= range_m) & (s >= math.sin(math.radians(lo_deg))) & (s <= math.sin(math.radians(hi_deg)))


def analyse_run(spec, saved: dict, window_s: float, out_dir: Path) -> tuple[list[dict], dict]:
    """The re-flown flight's own contacts (its report in out_dir, classified by contact_anatomy)."""
    key = spec.key
    m, s, truth, seen = fly_tapped(spec, out_dir)
    f = ca.load_flight(out_dir, spec.method, key)
    contacts = [c for c in ca.classify(f) if c.healthy and c.j]
    check = dict(key=key, saved_contacts=int(saved["collisions"]), refly_contacts=int(s["collisions"]),
                 same=int(saved["collisions"]) == int(s["collisions"]))
    lo0, hi0 = m.sensors.lidar_fov_deg
    range_m = float(m.sensors.lidar_range_m)
    tt, P, Q = truth["t_s"], truth["pos_m"], truth["quat"]
    Z = _quat_z_axis(Q)
    rows = []
    for c in contacts:
        i, j = c.i - 1, c.j - 1
        w = (tt >= c.t_s - window_s) & (tt <= c.t_s - LOOKBACK_S)
        if not w.any():
            continue
        row = dict(key=key, t_s=c.t_s, pair=f"{c.i}-{c.j}", phase=c.phase)
        for a, b, tag in ((i, j, "ij"), (j, i, "ji")):
            rel = P[w, b] - P[w, a]
            for name, (lo, hi, frame) in SENSORS.items():
                lo = lo0 if lo is None else lo
                hi = hi0 if hi is None else hi
                row[f"view_{tag}:{name}"] = float(in_view(rel, Z[w, a], lo, hi, frame, range_m).mean())
            ups = [(t, tr) for t, tr in seen[a + 1] if c.t_s - window_s <= t <= c.t_s - LOOKBACK_S]
            hit = 0
            for t, tr in ups:
                k = min(int(np.searchsorted(tt, t)), len(tt) - 1)
                if len(tr) and np.min(np.linalg.norm(tr - P[k, b], axis=1)) <= TRACK_MATCH_M:
                    hit += 1
            row[f"tracked_{tag}"] = hit / len(ups) if ups else math.nan
        k0 = max(int(np.searchsorted(tt, c.t_s - 0.2)) - 1, 0)
        rel = P[k0, j] - P[k0, i]
        d = float(np.linalg.norm(rel))
        row["dz_m"] = float(rel[2])
        row["horiz_m"] = float(np.linalg.norm(rel[:2]))
        for a, r, tag in ((i, rel, "i"), (j, -rel, "j")):
            row[f"tilt_{tag}_deg"] = math.degrees(math.acos(max(-1.0, min(1.0, float(Z[k0, a, 2])))))
            row[f"elev_body_{tag}_deg"] = math.degrees(math.asin(max(-1.0, min(1.0, float(r @ Z[k0, a]) / max(d, 1e-9)))))
        rows.append(row)
    return rows, check


SEEN_SHARE = 0.5   # a robot "saw" / "had in view" the other when it did over at least this share of the window


def _sides(r: dict, tag: str) -> int:
    """How many of the pair saw the other (0, 1, 2) by the columns `<tag>_ij` / `<tag>_ji`."""
    return int(r[f"{tag}_ij"] >= SEEN_SHARE) + int(r[f"{tag}_ji"] >= SEEN_SHARE)


def summarise(rows: list[dict]) -> str:
    """Per phase: both / one / neither of the pair tracked the other, and had it in view for each
    sensor (each >= SEEN_SHARE of the window), with the geometry at the onset."""
    lines = [f"{len(rows)} healthy robot-robot contacts in {len({r['key'] for r in rows})} flights; "
             f"each cell: both / one / neither of the pair (>= {SEEN_SHARE:.0%} of the window)", ""]
    by_phase = defaultdict(list)
    for r in rows:
        by_phase[r["phase"]].append(r)
    names = list(SENSORS)
    lines += ["| phase | contacts | flights | tracked the other | " + " | ".join(f"in view: {n}" for n in names)
              + " | dz median m / share abs dz > 0.3 | larger tilt of the pair, median deg "
              "| the upper robot's body elevation of the lower, median deg |",
              "|" + "---|" * (4 + len(names) + 3)]
    for ph in list(ca.PHASES) + ["all"]:
        rs = rows if ph == "all" else by_phase.get(ph, [])
        if not rs:
            continue

        def cell(tag):
            c = [_sides(r, tag) for r in rs]
            return f"{c.count(2)} / {c.count(1)} / {c.count(0)}"
        for r in rs:
            for n in names:
                r[f"v:{n}_ij"], r[f"v:{n}_ji"] = r[f"view_ij:{n}"], r[f"view_ji:{n}"]
        dz = np.array([r["dz_m"] for r in rs])
        tilt = np.array([max(r["tilt_i_deg"], r["tilt_j_deg"]) for r in rs])
        el_upper = np.array([r["elev_body_i_deg"] if r["dz_m"] < 0 else r["elev_body_j_deg"] for r in rs])
        lines.append(f"| {ph} | {len(rs)} | {len({r['key'] for r in rs})} | {cell('tracked')} | "
                     + " | ".join(cell(f"v:{n}") for n in names)
                     + f" | {np.median(dz):.2f} / {np.mean(np.abs(dz) > 0.3):.2f} | {np.median(tilt):.1f} "
                     f"| {np.median(el_upper):.1f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="contact_visibility", description=__doc__.split("\n\n")[0])
    ap.add_argument("grid", type=Path, help="the campaign's grid YAML (the runs are rebuilt from it)")
    ap.add_argument("out", nargs="+", type=Path)
    ap.add_argument("--keys", default=None, help="comma-separated run keys (default: every saved run)")
    ap.add_argument("--window", type=float, default=2.0, help="seconds before the onset")
    ap.add_argument("--json", type=Path, default=None, help="write every contact's row here")
    ap.add_argument("--refly", type=Path, required=True, help="directory for the re-flown runs' reports")
    a = ap.parse_args(argv)
    from swarmlift.campaign.grid import expand, load_grid
    keys = set(a.keys.split(",")) if a.keys else None
    rows, checks = [], []
    for out in a.out:
        with open(out / "runs.csv", newline="") as fh:
            runs = [r for r in csv.DictReader(fh) if not keys or r["key"] in keys]
        if not runs:
            continue
        grid = load_grid(a.grid, methods=sorted({r["method"] for r in runs}))
        specs = {s.key: s for s in expand(grid, repeats=1 + max(int(r["repeat"]) for r in runs))}
        for run in runs:
            od = Path(run["out_dir"]) if run.get("out_dir") else None
            if od is None or not (od / "summary.json").is_file():
                print(f"warning: {run['key']}: no saved run", file=sys.stderr)
                continue
            saved = json.loads((od / "summary.json").read_text())
            r, chk = analyse_run(specs[run["key"]], saved, a.window, a.refly / run["key"].replace("/", "__"))
            print(f"{run['key']}: {len(r)} healthy contacts; re-flown contacts {chk['refly_contacts']} "
                  f"(saved {chk['saved_contacts']}){'' if chk['same'] else ' (another flight: analysed as re-flown)'}",
                  file=sys.stderr)
            rows += r
            checks.append(chk)
    if a.json:
        a.json.write_text(json.dumps(dict(rows=rows, checks=checks), indent=1))
    print(summarise(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
