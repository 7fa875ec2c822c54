"""The anatomy of every contact of a fault-campaign slice flown with --save-runs:

    python tools/contact_anatomy.py OUT [OUT2 ...] [--methods a,b] [--all] [--list]

OUT is a campaign directory (runs.csv with each run's out_dir: summary.json, mission.json, the
10 Hz timeseries.csv). Each contact event of summary.json ("collision", the first
MAX_COLLISIONS_LOGGED of a flight) between healthy robots (the figure the strict criterion
counts; --all: every contact) is classified, from the world's truth in the report (a
measurement, never fed to the robots), by

- mission phase, from the flight's payload reference and the pair's agent phases: take-off
  (reference not yet rising), lift-off (rising to the lift altitude; the hand-over falls in it),
  carry (lifted, until the reference descends), lowering, release (either robot in RELEASE),
  after release (either robot in CLEAR / HOLD_CLEAR / LAND / DONE after the final release);
- the pair: ring neighbours at the start or not (across the ring), and after a motor failure
  whether both are the failed robot's neighbours (the pair that closes its gap);
- the shortest cable: one of the pair has the flight's shortest true cable (mission.json truth),
  and the pair's smaller horizontal distance from the payload centre (a robot drawn in over it);
- the robots' roles: link-lost (from its loss to ROLE_AFTER_S after it, "holding" when its stack
  is in LINK_LOST / FAILSAFE), neighbour of the motor-failed robot (one of its two nearest at the
  start, after the failure), GNSS-glitch and perception-dropout robot (during the fault and
  ROLE_AFTER_S after); "plain" otherwise;
- the geometry LOOKBACK_S before the contact (the last 10 Hz sample at or before): horizontal
  and vertical separation, closing speed, each cable's tension (slack below TAUT_N), each
  robot's horizontal distance from its own position reference (its design slot);
- who moved into whom: each robot's velocity relative to the payload reference's (the motion
  the whole formation shares) towards the other; "i" when i brings at least MOVER_SHARE of the
  closing speed, "both" otherwise, "drift" when closing slower than DRIFT_M_S;
- episodes: onsets of the same pair less than EPISODE_GAP_S after its previous onset are one
  episode (a pair that jitters in and out of the contact distance).

Prints, per method: the contacts per phase and the first contact of each flight per phase, the
roles, the geometry medians per phase, and (--list) one line per contact.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmlift.report.csv_writer import read_timeseries_csv

LOOKBACK_S = 0.2        # geometry taken this long before the contact onset
EPISODE_GAP_S = 1.0     # onsets of one pair closer than this are one episode
ROLE_AFTER_S = 3.0      # a fault's robot keeps its role this long after the fault ends
TAUT_N = 1.0            # the report's taut threshold (swarmlift/report/summary.py)
MOVER_SHARE = 0.7       # share of the closing speed that makes one robot the mover
DRIFT_M_S = 0.05        # closing slower than this: a drift, nobody moved in
REF_RISE_M = 0.02       # the payload reference has left / reached an altitude by this much
PHASES = ("takeoff", "liftoff", "carry", "lowering", "release", "after_release")
AFTER_RELEASE_MODES = {"clear", "hold_clear", "land", "done"}
HOLDING_MODES = {"link_lost", "failsafe"}
ROLES = ("link-lost", "link-lost-holding", "nbr-of-failed", "gnss-glitch", "perception-dropout")


@dataclass(frozen=True)
class Flight:
    """One saved run: its report's arrays (T samples, N robots) and the mission's fault events."""
    method: str
    key: str
    t_s: np.ndarray            # (T,)
    pos_m: np.ndarray          # (T, N, 3)
    vel_m_s: np.ndarray        # (T, N, 3)
    ref_m: np.ndarray          # (T, N, 3) each stack's position reference (NaN: none)
    tension_n: np.ndarray      # (T, N)
    mode: list                 # T x N agent phase names
    payload_ref_m: np.ndarray  # (T, 3) the consensus payload reference (NaN: none)
    payload_pos_m: np.ndarray  # (T, 3)
    cable_scale: np.ndarray    # (N,) each robot's true cable over its nominal (mission.json truth; 1 without)
    events: list               # summary.json "events"
    faults: list               # mission.json "events" (the world's scripted faults)
    collisions_healthy: int
    success: bool              # the strict criteria (summary.json)
    delivered: bool


@dataclass(frozen=True)
class Contact:
    """One classified contact event (robots 1-based; j = 0: ground, platform or payload)."""
    method: str
    key: str
    t_s: float
    kind: str
    i: int
    j: int
    healthy: bool
    first: bool                # the flight's first contact between healthy robots
    phase: str
    roles: tuple               # sorted roles present in the pair ("plain" when none)
    horiz_m: float
    vert_m: float
    closing_m_s: float
    tension_i_n: float
    tension_j_n: float
    off_ref_i_m: float
    off_ref_j_m: float
    mover: str                 # "i", "j", "both", "drift" ("-" for a contact with no second robot)
    mover_role: str            # the mover's role ("-" when both / drift)
    new_episode: bool          # not within EPISODE_GAP_S of the pair's previous onset
    after_failure: bool        # at or after the flight's motor failure
    adjacent: bool             # the pair were ring neighbours at the start (two nearest each)
    gap_pair: bool             # both are neighbours of the motor-failed robot (the ring closing its gap)
    shortest_cable: bool       # one of the pair has the flight's shortest true cable
    inner_radius_m: float      # the pair's smaller horizontal distance from the payload centre


def _mode(name: str) -> str:
    return name.strip().lower().split(".")[-1]


def load_flight(run_dir: Path, method: str, key: str) -> Flight:
    """Read summary.json, mission.json and timeseries.csv of one saved run."""
    s = json.loads((run_dir / "summary.json").read_text())
    m = json.loads((run_dir / "mission.json").read_text())
    rows = read_timeseries_csv(run_dir / "timeseries.csv")
    robots = sorted((k for k in rows if k.startswith("robot")), key=lambda k: int(k[5:]))

    def arr(cols, ent):
        return np.array([[float(r[c]) if r[c] != "" else math.nan for c in cols] for r in rows[ent]])

    xyz, v, ref = ("x_m", "y_m", "z_m"), ("vx_m_s", "vy_m_s", "vz_m_s"), ("ref_x_m", "ref_y_m", "ref_z_m")
    pay = rows["payload"]
    return Flight(method=method, key=key,
                  t_s=np.array([float(r["t_s"]) for r in pay]),
                  pos_m=np.stack([arr(xyz, k) for k in robots], axis=1),
                  vel_m_s=np.stack([arr(v, k) for k in robots], axis=1),
                  ref_m=np.stack([arr(ref, k) for k in robots], axis=1),
                  tension_n=np.stack([arr(("tension_n",), k)[:, 0] for k in robots], axis=1),
                  mode=[[_mode(rows[k][t]["mode"]) for k in robots] for t in range(len(pay))],
                  payload_ref_m=arr(ref, "payload"), payload_pos_m=arr(xyz, "payload"),
                  cable_scale=_cable_scale(m, len(robots)),
                  events=s["events"], faults=m.get("events", []),
                  collisions_healthy=int(s["collisions_healthy"]), success=bool(s.get("success", False)),
                  delivered=bool(s.get("delivered", False)))


def _cable_scale(mission: dict, n: int) -> np.ndarray:
    """True over nominal cable length per robot, from the saved mission's robots (1 when unknown)."""
    robots = mission.get("robots", {})
    listed = robots.get("list") or []
    if len(listed) != n:
        return np.ones(n)
    out = []
    for r in listed:
        nominal = float(r["cable_length_m"])
        true = (r.get("truth") or {}).get("cable_length_m")
        out.append(float(true) / nominal if true is not None else 1.0)
    return np.array(out)


@dataclass(frozen=True)
class PhaseTimes:
    lift_start_s: float
    lift_end_s: float
    lower_start_s: float


def phase_times(f: Flight) -> PhaseTimes:
    """When the payload reference starts rising, reaches its top, and starts descending."""
    z = f.payload_ref_m[:, 2]
    ok = np.isfinite(z)
    if not ok.any():
        return PhaseTimes(math.inf, math.inf, math.inf)
    z0, top = float(z[ok][0]), float(np.nanmax(z))
    t = f.t_s

    def first(mask, after=-math.inf):
        idx = np.nonzero(mask & ok & (t > after))[0]
        return float(t[idx[0]]) if len(idx) else math.inf

    lift0 = first(z > z0 + REF_RISE_M)
    lift1 = first(z >= top - REF_RISE_M)
    return PhaseTimes(lift0, lift1, first(z < top - REF_RISE_M, after=lift1))


def _sample_at(f: Flight, t_s: float) -> int:
    """Index of the last sample at or before t_s (the first if none)."""
    return max(int(np.searchsorted(f.t_s, t_s + 1e-9, side="right")) - 1, 0)


def _fault(f: Flight, kind: str):
    for e in f.faults:
        if e.get("type") == kind:
            return e
    return None


def roles_of(f: Flight, robot: int, t_s: float, k: int) -> list[str]:
    """The fault roles of robot (1-based) at t_s (sample k for its stack's phase)."""
    out = []
    ll = _fault(f, "link_loss")
    if ll and ll["robot"] == robot and ll["t_s"] <= t_s <= ll["t_s"] + ll["duration_s"] + ROLE_AFTER_S:
        out.append("link-lost-holding" if f.mode[k][robot - 1] in HOLDING_MODES else "link-lost")
    mf = _fault(f, "motor_failure")
    if mf and t_s >= mf["t_s"] and robot in _ring_neighbours(f, mf["robot"]):
        out.append("nbr-of-failed")
    for kind, name in (("gnss_glitch", "gnss-glitch"), ("perception_dropout", "perception-dropout")):
        e = _fault(f, kind)
        if e and e["robot"] == robot and e["t_s"] <= t_s <= e["t_s"] + e["duration_s"] + ROLE_AFTER_S:
            out.append(name)
    return out


def _ring_neighbours(f: Flight, robot: int) -> set[int]:
    """The two robots nearest to `robot` at the first sample (1-based)."""
    p = f.pos_m[0, :, :2]
    d = np.linalg.norm(p - p[robot - 1], axis=1)
    d[robot - 1] = math.inf
    return {int(i) + 1 for i in np.argsort(d)[:2]}


def mission_phase(f: Flight, pt: PhaseTimes, t_s: float, k: int, robots: list[int]) -> str:
    modes = {f.mode[k][r - 1] for r in robots}
    if t_s >= pt.lower_start_s and "release" in modes:
        return "release"
    if t_s >= pt.lower_start_s and modes & AFTER_RELEASE_MODES:
        return "after_release"
    if t_s < pt.lift_start_s:
        return "takeoff"
    if t_s < pt.lift_end_s:
        return "liftoff"
    if t_s < pt.lower_start_s:
        return "carry"
    return "lowering"


def _failed(f: Flight, robot: int, t_s: float) -> bool:
    mf = _fault(f, "motor_failure")
    return bool(mf and mf["robot"] == robot and t_s >= mf["t_s"])


def classify(f: Flight) -> list[Contact]:
    """Every logged contact of the flight, classified (see the module doc)."""
    pt = phase_times(f)
    out, first_done, last_onset = [], False, {}
    ref_v = _reference_velocity(f)
    for e in sorted((e for e in f.events if e.get("type") == "collision"), key=lambda e: e["t_s"]):
        t, i, j = float(e["t_s"]), int(e["robot"]), int(e.get("other", 0))
        healthy = not _failed(f, i, t) and not (j and _failed(f, j, t))
        k = _sample_at(f, t)
        kb = _sample_at(f, t - LOOKBACK_S)
        pair = [i, j] if j else [i]
        roles = sorted({r for rob in pair for r in roles_of(f, rob, t, k)}) or ["plain"]
        pi, vi = f.pos_m[kb, i - 1], f.vel_m_s[kb, i - 1] - ref_v[kb]
        ti = float(f.tension_n[kb, i - 1])
        oi = float(np.linalg.norm(pi[:2] - f.ref_m[kb, i - 1, :2]))
        if j:
            pj, vj = f.pos_m[kb, j - 1], f.vel_m_s[kb, j - 1] - ref_v[kb]
            d = pj - pi
            dist = float(np.linalg.norm(d))
            u = d / dist if dist > 1e-9 else np.zeros(3)
            a_i, a_j = float(vi @ u), float(-(vj @ u))        # each one's speed towards the other
            closing = a_i + a_j
            if closing < DRIFT_M_S:
                mover = "drift"
            elif a_i >= MOVER_SHARE * closing:
                mover = "i"
            elif a_j >= MOVER_SHARE * closing:
                mover = "j"
            else:
                mover = "both"
            if mover in ("i", "j"):
                rob = i if mover == "i" else j
                mover_role = "+".join(roles_of(f, rob, t, k)) or "plain"
            else:
                mover_role = "-"
            horiz, vert = float(np.linalg.norm(d[:2])), float(abs(d[2]))
            tj = float(f.tension_n[kb, j - 1])
            oj = float(np.linalg.norm(pj[:2] - f.ref_m[kb, j - 1, :2]))
        else:
            closing, horiz, vert, tj, oj, mover, mover_role = (float(np.linalg.norm(f.vel_m_s[kb, i - 1])),
                                                                math.nan, math.nan, math.nan, math.nan, "-", "-")
        first = healthy and not first_done
        first_done = first_done or healthy
        kind = e.get("contact", "robot-robot")
        new_ep = t - last_onset.get((kind, i, j), -math.inf) >= EPISODE_GAP_S
        last_onset[(kind, i, j)] = t
        mf = _fault(f, "motor_failure")
        after = bool(mf and t >= mf["t_s"])
        adjacent = bool(j) and j in _ring_neighbours(f, i)
        gap = after and bool(j) and {i, j} <= _ring_neighbours(f, mf["robot"])
        shortest = int(np.argmin(f.cable_scale)) + 1
        r_in = min(float(np.linalg.norm(f.pos_m[kb, r - 1, :2] - f.payload_pos_m[kb, :2])) for r in pair)
        out.append(Contact(f.method, f.key, t, kind, i, j, healthy, first,
                           mission_phase(f, pt, t, k, pair), tuple(roles), horiz, vert, closing,
                           ti, tj, oi, oj, mover, mover_role, new_ep, after, adjacent, gap,
                           bool(j) and shortest in pair and np.ptp(f.cable_scale) > 0, r_in))
    return out


def _reference_velocity(f: Flight) -> np.ndarray:
    """(T, 3) the payload reference's velocity (finite differences; 0 where it is not known)."""
    if len(f.t_s) < 2:
        return np.zeros((len(f.t_s), 3))
    v = np.gradient(f.payload_ref_m, f.t_s, axis=0)
    return np.where(np.isfinite(v), v, 0.0)


def load_campaign(out: Path, methods: set[str] | None = None) -> tuple[list[Flight], list[str]]:
    """The saved runs of a campaign directory (runs.csv rows with an out_dir), and warnings."""
    flights, warn = [], []
    with open(out / "runs.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            if methods and row["method"] not in methods:
                continue
            od = Path(row["out_dir"]) if row.get("out_dir") else None
            if od is None or not (od / "timeseries.csv").is_file():
                warn.append(f"{row['key']}: no saved run (fly with --save-runs)")
                continue
            f = load_flight(od, row["method"], row["key"])
            logged = sum(1 for e in f.events if e.get("type") == "collision")
            if logged < int(row["collisions"]):
                warn.append(f"{row['key']}: {logged} of {row['collisions']} contacts logged")
            flights.append(f)
    return flights, warn


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson 95 % interval of k successes in n."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def outcome_line(flights: list[Flight]) -> str:
    """Strict success (Wilson), delivered, healthy contacts per flight (summary.json figures)."""
    n = len(flights)
    k = sum(f.success for f in flights)
    lo, hi = wilson(k, n)
    per = [f.collisions_healthy for f in flights]
    return (f"strict success {k}/{n} (Wilson 95 % {100 * lo:.1f}-{100 * hi:.1f} %), delivered "
            f"{sum(f.delivered for f in flights)}/{n}, healthy contacts per flight median "
            f"{float(np.median(per)) if per else 0:.1f} (total {sum(per)})")


def _median(x) -> str:
    x = [v for v in x if math.isfinite(v)]
    return f"{float(np.median(x)):.2f}" if x else "-"


def report(flights: list[Flight], contacts: list[Contact], *, listing: bool = False) -> str:
    """The tables (markdown) per method."""
    lines = []
    by_method = defaultdict(list)
    for c in contacts:
        by_method[c.method].append(c)
    n_flights = Counter(f.method for f in flights)
    for method in sorted(n_flights):
        cs = by_method.get(method, [])
        n = n_flights[method]
        lines += [f"### {method}: {n} flights, {len(cs)} contacts counted "
                  f"({sum(f.collisions_healthy for f in flights if f.method == method)} healthy in summaries)", "",
                  outcome_line([f for f in flights if f.method == method]), "",
                  "| phase | contacts | episodes | robot-robot | flights with | first contacts | after a motor failure "
                  "| across the ring / gap pair | shortest cable in the pair | roles involved (contacts) | horiz m | vert m "
                  "| closing m/s | slack cable (either) | off own slot m (max of pair) | inner robot from payload centre m "
                  "| mover: one / both / drift |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for ph in PHASES:
            pc = [c for c in cs if c.phase == ph]
            if not pc:
                continue
            rr = [c for c in pc if c.j]
            roles = Counter(r for c in pc for r in c.roles)
            role_txt = ", ".join(f"{r} {roles[r]}" for r in (*ROLES, "plain") if roles[r])
            slack = sum(1 for c in rr if min(c.tension_i_n, c.tension_j_n) < TAUT_N)
            one = sum(1 for c in rr if c.mover in ("i", "j"))
            both = sum(1 for c in rr if c.mover == "both")
            drift = sum(1 for c in rr if c.mover == "drift")
            lines.append(f"| {ph} | {len(pc)} | {sum(c.new_episode for c in pc)} | {len(rr)} | {len({c.key for c in pc})} | {sum(c.first for c in pc)} "
                         f"| {sum(c.after_failure for c in pc)} "
                         f"| {sum(not c.adjacent for c in rr)} / {sum(c.gap_pair for c in rr)} "
                         f"| {sum(c.shortest_cable for c in rr)} | {role_txt} | {_median(c.horiz_m for c in rr)} | {_median(c.vert_m for c in rr)} "
                         f"| {_median(c.closing_m_s for c in rr)} | {slack} / {len(rr)} "
                         f"| {_median(max(c.off_ref_i_m, c.off_ref_j_m) for c in rr)} "
                         f"| {_median(c.inner_radius_m for c in rr)} | {one} / {both} / {drift} |")
        movers = Counter(c.mover_role for c in cs if c.mover in ("i", "j"))
        per_flight = sorted(Counter(c.key for c in cs).get(f.key, 0) for f in flights if f.method == method)
        lines += ["", f"contacts per flight: median {float(np.median(per_flight)) if per_flight else 0:.1f}, "
                  f"total {sum(per_flight)}; the one robot that moved in was: "
                  + (", ".join(f"{r} {k}" for r, k in movers.most_common()) or "-"), ""]
        if listing:
            lines.append("| flight | t s | pair | kind | phase | roles | horiz | vert | closing | T_i | T_j | mover |")
            lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
            for c in cs:
                lines.append(f"| {c.key} | {c.t_s:.2f} | {c.i}-{c.j} | {c.kind} | {c.phase} | {'+'.join(c.roles)} "
                             f"| {c.horiz_m:.2f} | {c.vert_m:.2f} | {c.closing_m_s:.2f} | {c.tension_i_n:.1f} "
                             f"| {c.tension_j_n:.1f} | {c.mover} |")
            lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="contact_anatomy", description=__doc__.split("\n\n")[0])
    ap.add_argument("out", nargs="+", type=Path, help="campaign directories flown with --save-runs")
    ap.add_argument("--methods", default=None, help="comma-separated methods (default: all)")
    ap.add_argument("--all", action="store_true", help="every contact, not only those between healthy robots")
    ap.add_argument("--list", action="store_true", help="one line per contact")
    a = ap.parse_args(argv)
    methods = set(a.methods.split(",")) if a.methods else None
    flights, contacts = [], []
    for out in a.out:
        if not (out / "runs.csv").is_file():
            print(f"contact_anatomy: {out}: no runs.csv (not a campaign directory)", file=sys.stderr)
            return 2
        fl, warn = load_campaign(out, methods)
        for w in warn:
            print(f"warning: {w}", file=sys.stderr)
        flights += fl
    for f in flights:
        contacts += [c for c in classify(f) if a.all or c.healthy]
    print(report(flights, contacts, listing=a.list))
    return 0


if __name__ == "__main__":
    sys.exit(main())
