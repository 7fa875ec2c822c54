"""Campaign grids: a base mission, methods, factors with levels, repeats -> a list of `RunSpec`.

A grid file (`mission/campaigns/*.yaml`) looks like

    name: fig5
    base_mission: {...}            # an inline mission mapping, or
    base_mission_file: x.yaml      # a mission file (relative to the grid file)
    methods: [dissipative_paper, dissipative, formation, payload_leader,
              dissipative-no_centre_integral,                       # one addition off
              {name: bare_leader, type: payload_leader,             # any switch set, named
               additions: {effective_mass: false, centre_integral: false}}]
    repeats: 10
    duration_s: 25                 # simulated seconds per flight (CLI --duration overrides)
    seed: 5000                     # base of the per-run seeds
    factors:
      load:
        levels:
          - {label: 3kg, payload_mass_kg: 3}

One factor is varied at a time (the paper's Fig. 5 design); every other knob stays at the base
mission's value. The seed of a run depends on (grid seed, factor, level, repeat) only, so the
three methods see the same random cable lengths, capabilities, sensor noise and wind
(common random numbers). A level is a mapping of knobs, applied by `apply_level`.
"""
from __future__ import annotations

import copy
import math
import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from mission.loader import MissionError, parse_mission, read_yaml
from mission.schema import Mission
from swarmlift.campaign import faults as combined

METHODS = ("dissipative_paper", "dissipative", "formation", "payload_leader")   # the default methods of a grid
CONTROLLER_TYPES = ("dissipative", "dissipative_paper", "formation", "payload_leader")

# knobs a level may set (documented in docs/CAMPAIGN.md)
KNOBS = {"label", "cable_uncertainty_m", "cable_uncertainty_frac", "capability_n", "payload_mass_kg",
         "payload_mass_scale", "perception_range_m", "set", "events", "random_fault", "combined_faults"}


@dataclass(frozen=True)
class RunSpec:
    """One flight of a campaign. Small and picklable (sent to worker processes / Dask)."""
    key: str                      # unique within the campaign: factor/level/method/repeat
    grid: str
    method: str
    factor: str
    level: str
    repeat: int
    seed: int
    mission: dict                 # the fully built mission mapping (validated again in the worker)
    duration_s: Optional[float] = None
    out_dir: Optional[str] = None


@dataclass
class Grid:
    name: str
    base_mission: dict
    methods: list[str]
    factors: dict[str, list[dict]]
    repeats: int = 10
    duration_s: Optional[float] = None
    seed: int = 0
    paper_ratio: dict[str, float] = field(default_factory=dict)
    kind: str = "benchmark"       # "benchmark" (ratios, Fig. 5 plots) or "faults" (success rate)
    source: str = "<grid>"
    # method name -> {"type": controller type, "additions": {addition: bool}} (parse_method)
    method_controllers: dict[str, dict] = field(default_factory=dict)

    def controller_of(self, method: str) -> dict:
        """The controller.type and the controller.additions switches a method flies."""
        return self.method_controllers.get(method) or {"type": method, "additions": {}, "gains": {}}


class GridError(ValueError):
    """A grid file that cannot be run; the message says where."""


def run_seed(grid_seed: int, factor: str, level: str, repeat: int) -> int:
    """Deterministic 31-bit seed shared by every method of one (factor, level, repeat)."""
    h = hashlib.sha256(f"{grid_seed}/{factor}/{level}/{repeat}".encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


def load_grid(path: str | Path, methods: list | None = None) -> Grid:
    """The grid file; `methods` (swarmlift campaign --methods) selects its methods by name before
    it is parsed: a name the file lists keeps the file's entry (its type, additions and gains, e.g.
    fig5_quick's tuned dissipative gains), any other name is a bare method; they are checked as the
    file's are and a `flights` total is shared out over them."""
    p = Path(path)
    d = read_yaml(p, GridError, what="grid")
    if methods is not None and isinstance(d, dict):
        listed = {_method_name(e): e for e in d.get("methods") or [] if _method_name(e) is not None}
        d = dict(d, methods=[listed.get(m, m) for m in methods])
    return parse_grid(d, source=str(p), base_dir=p.parent)


def _method_name(entry: Any) -> str | None:
    """The name of a grid file's method entry (a string, or a mapping's `name`); None if malformed
    (parse_grid reports it if it is flown)."""
    if isinstance(entry, str):
        return entry
    if isinstance(entry, dict) and isinstance(entry.get("name"), str):
        return entry["name"]
    return None


def parse_grid(d: Any, source: str = "<grid>", base_dir: Path | None = None) -> Grid:
    if not isinstance(d, dict):
        raise GridError(f"{source}: a grid must be a YAML mapping")
    unknown = set(d) - {"name", "description", "base_mission", "base_mission_file", "methods", "repeats",
                        "duration_s", "seed", "factors", "paper_ratio", "kind", "flights"}
    if unknown:
        raise GridError(f"{source}: unknown keys {sorted(unknown)}")
    if "base_mission" in d:
        base = d["base_mission"]
    elif "base_mission_file" in d:
        if not isinstance(d["base_mission_file"], str) or not d["base_mission_file"] or "\x00" in d["base_mission_file"]:
            raise GridError(f"{source}: base_mission_file must be a file name, got {d['base_mission_file']!r}")
        mp = Path(d["base_mission_file"])
        if not mp.is_absolute() and base_dir is not None:
            mp = base_dir / mp
        if not mp.is_file():
            raise GridError(f"{source}: base_mission_file {mp} does not exist")
        base = read_yaml(mp, GridError)
    else:
        raise GridError(f"{source}: give base_mission or base_mission_file")
    try:
        parse_mission(base, f"{source}:base_mission")
    except MissionError as err:
        raise GridError(f"{source}: base_mission is not a valid mission:\n{err}") from None
    raw_methods = d.get("methods", list(METHODS))
    if not isinstance(raw_methods, list) or not raw_methods:
        raise GridError(f"{source}: methods must be a non-empty list")
    methods, controllers = [], {}
    for j, entry in enumerate(raw_methods):
        name, ctrl = parse_method(entry, f"{source}: methods[{j}]")
        if name in controllers:
            raise GridError(f"{source}: methods[{j}]: method {name!r} is listed twice")
        methods.append(name)
        controllers[name] = ctrl
    raw_factors = d.get("factors") or {}
    if not isinstance(raw_factors, dict):
        raise GridError(f"{source}: factors must be a mapping of factor name -> levels")
    factors: dict[str, list[dict]] = {}
    for fname, fd in raw_factors.items():
        _check_name(fname, f"{source}: factors.{fname}")
        levels = fd.get("levels") if isinstance(fd, dict) else fd
        if not isinstance(levels, list) or not levels:
            raise GridError(f"{source}: factors.{fname} needs a non-empty list of levels")
        out = []
        for j, lv in enumerate(levels):
            where = f"{source}: factors.{fname}.levels[{j}]"
            if not isinstance(lv, dict) or "label" not in lv:
                raise GridError(f"{where} must be a mapping with a label")
            bad = set(lv) - KNOBS
            if bad:
                raise GridError(f"{where}: unknown knobs {sorted(bad)}")
            _check_name(lv["label"], f"{where}.label")
            lv = dict(lv, label=str(lv["label"]))
            _check_level(base, lv, where)
            out.append(lv)
        labels = [lv["label"] for lv in out]
        if len(set(labels)) != len(labels):
            raise GridError(f"{source}: factors.{fname}: duplicate level labels {labels}")
        factors[str(fname)] = out
    if not factors:
        raise GridError(f"{source}: no factors")
    if "repeats" in d and "flights" in d:
        raise GridError(f"{source}: give repeats or flights, not both")
    if "flights" in d:      # a total: the seeds are shared out over the methods (at least `flights` in all)
        flights = _number(d, "flights", None, source, integer=True, lo=1, hi=1_000_000)
        d = dict(d, repeats=max(1, math.ceil(flights / len(methods))))
    repeats = _number(d, "repeats", 10, source, integer=True, lo=1, hi=100_000)
    seed = _number(d, "seed", 0, source, integer=True, lo=0, hi=2**63 - 1)
    duration = None if d.get("duration_s") is None else _number(d, "duration_s", None, source, lo=1e-3, hi=36000)
    paper_ratio = d.get("paper_ratio") or {}
    if not isinstance(paper_ratio, dict) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < 1e6 for v in paper_ratio.values()):
        raise GridError(f"{source}: paper_ratio must map names to numbers >= 0, got {paper_ratio!r}")
    kind = d.get("kind", "benchmark")
    if kind not in ("benchmark", "faults"):
        raise GridError(f"{source}: kind must be 'benchmark' or 'faults', got {kind!r}")
    name = d.get("name", Path(source).stem)
    _check_name(name, f"{source}: name")
    return Grid(name=str(name), base_mission=base, methods=list(methods), factors=factors, repeats=repeats,
                duration_s=duration, seed=seed, paper_ratio=dict(paper_ratio), kind=kind, source=source,
                method_controllers=controllers)


MAX_NAME_CHARS = 40


def _check_name(value, where: str) -> None:
    """Grid, factor and level names go into mission names and run folder names: plain text."""
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise GridError(f"{where}: must be a short text, got {type(value).__name__}")
    text = str(value)
    if not 1 <= len(text) <= MAX_NAME_CHARS or text != text.strip() or text.startswith("."):
        raise GridError(f"{where}: must be 1..{MAX_NAME_CHARS} characters, no leading '.' or spaces, got {text!r}")
    if any(c in "/\\" or ord(c) < 32 or ord(c) == 127 for c in text):
        raise GridError(f"{where}: must not contain path separators or control characters, got {text!r}")


def _number(d: dict, key: str, default, source: str, *, integer: bool = False, lo: float, hi: float):
    v = d.get(key, default)
    ok = isinstance(v, int) if integer else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok or not lo <= v <= hi:
        kind = "a whole number" if integer else "a number"
        raise GridError(f"{source}: {key} must be {kind} in [{lo:g}, {hi:g}], got {v!r}")
    return int(v) if integer else float(v)


def _pair(lv: dict, knob: str, where: str, lo: float, hi: float) -> None:
    v = lv[knob]
    if (not isinstance(v, list) or len(v) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)
            or not lo <= v[0] <= v[1] <= hi):
        raise GridError(f"{where}.{knob}: must be [low, high] with {lo:g} <= low <= high <= {hi:g}, got {v!r}")


def _check_level(base: dict, lv: dict, where: str) -> None:
    """Each knob's shape and range, then the mission the level builds (seed 0) must validate."""
    for knob, lo, hi in (("payload_mass_kg", 1e-3, 5000), ("cable_uncertainty_m", 0, 50),
                         ("cable_uncertainty_frac", 0, 0.95), ("perception_range_m", 1e-3, 1000)):
        if knob in lv:
            v = lv[knob]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
                raise GridError(f"{where}.{knob}: must be a number in [{lo:g}, {hi:g}], got {v!r}")
    if "payload_mass_scale" in lv:
        _pair(lv, "payload_mass_scale", where, 1e-3, 100)
    if "capability_n" in lv:
        _pair(lv, "capability_n", where, 0, 1e4)
    if "set" in lv and (not isinstance(lv["set"], dict) or not all(
            isinstance(k, str) and k and all(p.isidentifier() for p in k.split(".")) for k in lv["set"])):
        raise GridError(f"{where}.set: must map dotted mission fields (e.g. controller.max_speed_m_s) to values")
    if "events" in lv and not (isinstance(lv["events"], list) and all(isinstance(e, dict) for e in lv["events"])):
        raise GridError(f"{where}.events: must be a list of event mappings")
    if "random_fault" in lv:
        rf = lv["random_fault"]
        if not isinstance(rf, dict) or set(rf) - {"type", "t_s", "duration_s", "motor"} or \
                rf.get("type") not in ("motor_failure", "link_loss", "perception_dropout", "release"):
            raise GridError(f"{where}.random_fault: must be {{type: motor_failure|link_loss|perception_dropout|"
                            f"release, t_s: [lo, hi], duration_s, motor}}, got {rf!r}")
        if "t_s" in rf:
            _pair(rf, "t_s", f"{where}.random_fault", 0, 36000)
        for k, lo, hi in (("duration_s", 1e-3, 36000), ("motor", 1, 4)):
            if k in rf and (isinstance(rf[k], bool) or not isinstance(rf[k], (int, float)) or not lo <= rf[k] <= hi):
                raise GridError(f"{where}.random_fault.{k}: must be a number in [{lo:g}, {hi:g}], got {rf[k]!r}")
    if "combined_faults" in lv:
        problems = combined.check_spec(lv["combined_faults"], f"{where}.combined_faults",
                                       parse_mission(base).robot_count)
        if problems:
            raise GridError("\n".join(problems))
    try:
        built = apply_level(base, lv, 0)
        parse_mission(built, where)
    except MissionError as err:
        raise GridError(f"{where}: the mission it builds is not valid:\n{err}") from None
    except (TypeError, AttributeError, KeyError, ValueError) as err:   # a `set` path through a non-mapping
        raise GridError(f"{where}: cannot apply this level to the base mission ({err})") from None



def _addition_names() -> tuple[str, ...]:
    from mission.schema import ControllerAdditions
    return tuple(ControllerAdditions.model_fields)


def _applicable(ctype: str) -> tuple[str, ...]:
    """The additions a controller type reads (the dissipative law all; a baseline its engineering)."""
    if ctype == "dissipative":
        return _addition_names()
    if ctype in ("formation", "payload_leader"):
        from flightstack.control.baselines import BASELINE_ADDITIONS
        return BASELINE_ADDITIONS
    return ()


def parse_method(entry: Any, where: str) -> tuple[str, dict]:
    """A grid's method: a controller type (`dissipative`, `dissipative_paper`, `formation`,
    `payload_leader`), a type with additions switched off by name (`dissipative-no_tension_admittance`,
    `formation-no_effective_mass-no_centre_integral`), or a mapping {name, type (default dissipative),
    additions: {addition: bool}, gains: {gain: number} (over the base's controller.gains, e.g. tuned)}. Returns (name, {"type", "additions"}); bad input -> GridError (one line)."""
    if isinstance(entry, str):
        ctype, *offs = entry.split("-")
        adds = {}
        for o in offs:
            if not o.startswith("no_") or len(o) <= 3:
                raise GridError(f"{where}: {entry!r}: a variant is TYPE-no_ADDITION, got part {o!r}")
            adds[o[3:]] = False
        name, gains = entry, {}
    elif isinstance(entry, dict):
        bad = set(entry) - {"name", "type", "additions", "gains"}
        if bad:
            raise GridError(f"{where}: unknown keys {sorted(bad)} (have name, type, additions, gains)")
        if not isinstance(entry.get("name"), str) or not entry["name"]:
            raise GridError(f"{where}: a method mapping needs a name")
        name, ctype = entry["name"], entry.get("type", "dissipative")
        adds = entry.get("additions") or {}
        if not isinstance(adds, dict) or not all(isinstance(v, bool) for v in adds.values()):
            raise GridError(f"{where}: {name!r}: additions must map addition names to true/false")
        gains = entry.get("gains") or {}
        if not isinstance(gains, dict) or not all(
                isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for k, v in gains.items()):
            raise GridError(f"{where}: {name!r}: gains must map gain names (controller.gains) to finite numbers")
    else:
        raise GridError(f"{where}: a method is a name or a mapping {{name, type, additions}}, got {entry!r}")
    if ctype not in CONTROLLER_TYPES:
        raise GridError(f"{where}: unknown method {ctype!r} (have {list(CONTROLLER_TYPES)})")
    ok = _applicable(ctype)
    for a in adds:
        if a not in _addition_names():
            raise GridError(f"{where}: {name!r}: unknown addition {a!r} (have {list(_addition_names())})")
        if a not in ok:
            raise GridError(f"{where}: {name!r}: addition {a!r} does not apply to {ctype}"
                            + (" (the paper's law has none)" if ctype == "dissipative_paper" else f" (have {list(ok)})"))
    return name, {"type": ctype, "additions": dict(adds), "gains": {k: float(v) for k, v in gains.items()}}


# ---------------------------------------------------------------- level -> mission overrides

def _robot_list(m: dict) -> list[dict]:
    """Make the robots explicit (one entry per robot) so per-robot knobs can be set."""
    robots = m.setdefault("robots", {})
    if not robots.get("list"):
        n = int(robots["count"])
        robots["list"] = [{} for _ in range(n)]
    return robots["list"]


def _set_path(m: dict, dotted: str, value) -> None:
    node = m
    parts = dotted.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value


def _thrust_scale_for_capability(mission: Mission, capability_n: np.ndarray, extra_mass_kg: np.ndarray) -> np.ndarray:
    """Inverse of the flight stack's capability (flightstack/control/design.py: capability_n):
    C = f_load * T_max * s - (m + m_cw) g  ->  s = (C + (m + m_cw) g) / (f_load * T_max)."""
    c = mission.controller
    g = mission.world.gravity_m_s2
    return (capability_n + (c.vehicle_mass_kg + extra_mass_kg) * g) / (c.load_thrust_fraction * c.vehicle_max_thrust_n)


def _truth(entry: dict) -> dict:
    """The `truth:` block of a robot or payload mapping (created empty if absent)."""
    t = entry.get("truth")
    if t is None:
        t = entry["truth"] = {}
    return t


def apply_level(base: dict, level: dict, seed: int) -> dict:
    """The base mission with one level's knobs applied; random draws come from `seed`.
    Cable, capability and payload-mass draws go into the world's `truth:` only: the robots are
    still told the base mission's nominal values (mission/README.md, "Nominal values and truth")."""
    m = copy.deepcopy(base)
    rng = np.random.default_rng(seed)
    m["seed"] = int(seed)
    base_m = parse_mission(base)
    n = base_m.robot_count
    defaults = m.get("robots", {}).get("defaults", {})
    if "payload_mass_kg" in level:
        _truth(m.setdefault("payload", {}))["mass_kg"] = float(level["payload_mass_kg"])
    if "payload_mass_scale" in level:
        lo, hi = level["payload_mass_scale"]
        pay = m["payload"]
        _truth(pay)["mass_kg"] = float(_truth(pay).get("mass_kg") or pay["mass_kg"]) * float(rng.uniform(lo, hi))
    if "cable_uncertainty_m" in level or "cable_uncertainty_frac" in level:
        robots = _robot_list(m)
        mean = np.array([float(r.get("cable_length_m", defaults.get("cable_length_m", 2.02))) for r in robots])
        half = (float(level["cable_uncertainty_m"]) if "cable_uncertainty_m" in level
                else float(level["cable_uncertainty_frac"]) * mean)
        lengths = mean + rng.uniform(-1.0, 1.0, size=n) * half
        for r, L in zip(robots, lengths):
            _truth(r)["cable_length_m"] = round(float(max(L, 0.05)), 4)
        _slack_starts(m)
    if "capability_n" in level:
        lo, hi = level["capability_n"]
        robots = _robot_list(m)
        cap = rng.uniform(float(lo), float(hi), size=n)
        cw = np.array([float(r.get("counterweight_kg", defaults.get("counterweight_kg", 0.0))) for r in robots])
        scale = _thrust_scale_for_capability(base_m, cap, cw)
        for r, s in zip(robots, scale):
            _truth(r)["thrust_scale"] = round(float(s), 5)
    if "perception_range_m" in level:
        r_m = float(level["perception_range_m"])
        m.setdefault("robots", {}).setdefault("defaults", {})["perception_range_m"] = r_m
        m.setdefault("sensors", {})["lidar_range_m"] = r_m
    for dotted, value in (level.get("set") or {}).items():
        _set_path(m, dotted, copy.deepcopy(value))
    if level.get("events"):
        m.setdefault("events", []).extend(copy.deepcopy(level["events"]))
    if level.get("random_fault"):
        m.setdefault("events", []).extend(_random_fault(level["random_fault"], n, rng))
    if level.get("combined_faults"):
        combined.draw(m, level["combined_faults"], n, rng)
    return m


START_CLEARANCE_M = 1.0   # robot centres at least this far apart at the start (0.9 m prop envelopes)


def _slack_starts(m: dict, slack: float = 0.85) -> None:
    """Start positions that fit the cables: a robot may start at most `slack` x its cable length
    (horizontally) from the payload, or its cable would start stretched (an impulsive jerk at
    t = 0). If any robot's ring slot is too far for its cable, the ring is re-laid out:

    - the robots keep the ring's bearings, but the shorter half of the cables take every other
      slot, so two pulled-in robots are never neighbours;
    - each robot sits at min(ring radius, slack x L); then, for every pair closer than
      START_CLEARANCE_M, the one with more cable to spare moves outward along its bearing
      (never beyond slack x L) until they clear or it runs out of cable.

    With equal cables nothing moves, so level "0" of a cable factor flies the base layout."""
    probe = copy.deepcopy(m)           # the layout before the fix-up may stretch a cable: validate
    for r in _robot_list(probe):         # it without the start-reach check (robots unhooked)
        r["attached"] = False
    mm = parse_mission(probe)
    n = mm.robot_count
    starts = mm.robot_start_positions()
    p0 = np.asarray(mm.payload.start_m, dtype=float)
    rel = starts[:, :2] - p0[:2]
    dist = np.hypot(rel[:, 0], rel[:, 1])
    limit = slack * np.array([mm.robot_truth(k).cable_length_m for k in range(1, n + 1)])   # the real cords
    if not np.any(dist > limit + 1e-9):
        return
    bearing = np.arctan2(rel[:, 1], rel[:, 0])
    slots = np.argsort(bearing, kind="stable")                 # ring slots in angular order
    order = np.argsort(limit, kind="stable")                   # robots, shortest cable first
    half = (n + 1) // 2
    slot_of = np.empty(n, dtype=int)
    slot_of[order[:half]] = slots[0::2][:half]
    slot_of[order[half:]] = slots[1::2][: n - half]
    ang = bearing[slot_of]
    radius = np.minimum(dist[slot_of], limit)
    for _ in range(50):
        xy = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1)) + np.eye(n) * 1e9
        i, j = np.unravel_index(np.argmin(d), d.shape)
        if d[i, j] >= START_CLEARANCE_M:
            break
        k = i if (limit[i] - radius[i]) >= (limit[j] - radius[j]) else j
        if limit[k] - radius[k] < 1e-6:
            break                                              # no cable to spare: counted, not hidden
        radius[k] = min(limit[k], radius[k] + 0.05)
    for k, r in enumerate(_robot_list(m)):
        x, y = p0[0] + radius[k] * np.cos(ang[k]), p0[1] + radius[k] * np.sin(ang[k])
        r["start_m"] = [round(float(x), 4), round(float(y), 4), float(starts[k, 2])]


def _random_fault(spec: dict, n: int, rng: np.random.Generator) -> list[dict]:
    """One event of `spec['type']` on a random robot at a random time in `spec['t_s']` = [lo, hi]."""
    lo, hi = spec.get("t_s", [5.0, 10.0])
    ev = {"type": spec["type"], "robot": int(rng.integers(1, n + 1)), "t_s": round(float(rng.uniform(lo, hi)), 3)}
    if spec["type"] in ("link_loss", "perception_dropout"):
        ev["duration_s"] = float(spec.get("duration_s", 3.0))
    if spec["type"] == "motor_failure" and spec.get("motor") is not None:
        ev["motor"] = int(spec["motor"])
    return [ev]


def expand(grid: Grid, duration_s: float | None = None, repeats: int | None = None,
           out_root: str | Path | None = None) -> list[RunSpec]:
    """Every flight of the grid, in a stable order (factor, level, repeat, method)."""
    reps = grid.repeats if repeats is None else int(repeats)
    dur = duration_s if duration_s is not None else grid.duration_s
    specs = []
    for factor, levels in grid.factors.items():
        for level in levels:
            for rep in range(reps):
                seed = run_seed(grid.seed, factor, level["label"], rep)
                built = apply_level(grid.base_mission, level, seed)
                for method in grid.methods:
                    m = copy.deepcopy(built)
                    ctrl = grid.controller_of(method)
                    m.setdefault("controller", {})["type"] = ctrl["type"]
                    if ctrl["type"] == "dissipative_paper":     # the paper's law: the base's switches do not apply
                        m["controller"].pop("additions", None)
                    if ctrl["additions"]:
                        m["controller"]["additions"] = dict(m["controller"].get("additions") or {}, **ctrl["additions"])
                    if ctrl["gains"]:                      # the method's own (tuned) gains over the base's
                        m["controller"]["gains"] = dict(m["controller"].get("gains") or {}, **ctrl["gains"])
                    m["name"] = f"{grid.name}-{factor}-{level['label']}-{method}-{rep}"
                    key = f"{factor}/{level['label']}/{method}/{rep}"
                    od = None
                    if out_root is not None:
                        od = str(Path(out_root) / "runs" / key.replace("/", "__").replace(" ", "_"))
                    specs.append(RunSpec(key=key, grid=grid.name, method=method, factor=factor,
                                         level=level["label"], repeat=rep, seed=seed, mission=m,
                                         duration_s=dur, out_dir=od))
    return specs


def build_mission(spec: RunSpec) -> Mission:
    return parse_mission(spec.mission, spec.key)
