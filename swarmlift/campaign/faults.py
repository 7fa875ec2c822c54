"""Combined faults, as in the field (issue 13): the `combined_faults` knob of a grid level, the
runs.csv columns that say which faults a flight had, and which strict criterion failed first.

A level with `combined_faults` gets, per flight (drawn from the run's seed, docs/CAMPAIGN.md):
- motor_failure: one robot's motors (all, or one of four) stop at t ~ U(t_s);
- link_loss: another robot's MAVLink link is cut for U(duration_s) s at t ~ U(t_s);
- link_model: every robot's link has loss ~ U(loss), latency ~ U(latency_s), jitter ~ U(jitter_s);
- gusts: `count` 1-cosine gusts at t ~ U(t_s), U(duration_s) long, of `amplitude_m_s` in a random
  horizontal direction, on top of the base mission's wind (Beaufort 4, turbulence);
- gnss_glitch: a third robot's GNSS fails (`failure`, default wrong) for U(duration_s) s;
- perception_dropout: a fourth robot's LiDAR and camera deliver nothing for U(duration_s) s.
The four faulted robots are different robots. Payload mass and cable lengths are the existing
knobs (`payload_mass_scale`, `cable_uncertainty_frac`): truth only, the robots fly nominal values.
"""
from __future__ import annotations

import math

import numpy as np

from mission.schema import (
    GnssGlitchEvent,
    LinkLossEvent,
    Mission,
    MotorFailureEvent,
    PerceptionDropoutEvent,
)

KINDS = ("motor_failure", "link_loss", "link_model", "gusts", "gnss_glitch", "perception_dropout")
_RANGES = {"motor_failure": ("t_s",), "link_loss": ("t_s", "duration_s"),
           "link_model": ("loss", "latency_s", "jitter_s"), "gusts": ("t_s", "duration_s"),
           "gnss_glitch": ("t_s", "duration_s"), "perception_dropout": ("t_s", "duration_s")}
_SCALARS = {"motor_failure": {"all_motors_probability": (0.0, 1.0)},
            "gusts": {"count": (1, 10), "amplitude_m_s": (0.0, 20.0)}}
_LIMITS = {"t_s": (0.0, 36000.0), "duration_s": (1e-3, 36000.0), "loss": (0.0, 0.99),
           "latency_s": (0.0, 10.0), "jitter_s": (0.0, 10.0)}
FAULTED_ROBOTS = 4          # motor, link, GNSS and perception faults hit four different robots

# runs.csv columns (runner.COLUMNS), computed from the flown mission by `fault_columns`
COLUMNS = ["faults", "motor_failure_robot", "motor_failure_motor", "motor_failure_t_s",
           "link_loss_robot", "link_loss_t_s", "link_loss_duration_s",
           "link_loss_rate", "link_latency_s", "link_jitter_s",
           "payload_mass_scale", "cable_scale_min", "cable_scale_max",
           "wind_beaufort", "gusts", "gnss_noise_m", "gnss_glitch_robot", "gnss_glitch_t_s",
           "gnss_glitch_duration_s", "perception_dropout_robot", "perception_dropout_t_s",
           "perception_dropout_duration_s", "first_failure"]

# strict criteria in the order they are named; the timed ones are ranked by when they happened
CRITERIA = ("contact", "robot_down", "dropped", "released", "delivered")


def check_spec(spec, where: str, robot_count: int) -> list[str]:
    """Problems of a `combined_faults` mapping (empty: fine), one line each."""
    if not isinstance(spec, dict) or not spec or set(spec) - set(KINDS):
        return [f"{where}: must map some of {list(KINDS)} to their ranges, got {spec!r}"]
    out = []
    for kind, d in spec.items():
        w = f"{where}.{kind}"
        allowed = set(_RANGES[kind]) | set(_SCALARS.get(kind, {})) | ({"failure"} if kind == "gnss_glitch" else set())
        if not isinstance(d, dict) or set(d) - allowed or not set(_RANGES[kind]) <= set(d):
            out.append(f"{w}: needs {list(_RANGES[kind])} as [low, high] (may also set "
                       f"{sorted(allowed - set(_RANGES[kind]))}), got {d!r}")
            continue
        for key in _RANGES[kind]:
            lo, hi = _LIMITS[key]
            v = d[key]
            if (not isinstance(v, list) or len(v) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float))
                                                                 for x in v) or not lo <= v[0] <= v[1] <= hi):
                out.append(f"{w}.{key}: must be [low, high] with {lo:g} <= low <= high <= {hi:g}, got {v!r}")
        for key, (lo, hi) in _SCALARS.get(kind, {}).items():
            v = d.get(key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi
                                  or (key == "count" and not isinstance(v, int))):
                out.append(f"{w}.{key}: must be a number in [{lo:g}, {hi:g}], got {v!r}")
        if kind == "gnss_glitch" and d.get("failure", "wrong") not in ("wrong", "stuck", "off"):
            out.append(f"{w}.failure: must be wrong, stuck or off, got {d['failure']!r}")
    robots_needed = sum(k in spec for k in ("motor_failure", "link_loss", "gnss_glitch", "perception_dropout"))
    if robots_needed > robot_count:
        out.append(f"{where}: {robots_needed} robot faults need as many robots, the mission has {robot_count}")
    return out


def _u(rng: np.random.Generator, pair, nd: int = 3) -> float:
    return round(float(rng.uniform(float(pair[0]), float(pair[1]))), nd)


def draw(m: dict, spec: dict, n: int, rng: np.random.Generator) -> None:
    """Add the drawn faults to the mission mapping `m` (events, link model, gusts). Draws are
    made in a fixed order whatever the spec holds (robots first), so a kind's draw does not
    depend on which other kinds the spec has."""
    robots = [int(k) + 1 for k in rng.permutation(n)[:min(n, FAULTED_ROBOTS)]]
    u = rng.uniform(size=16)            # one block of uniforms: fixed positions per kind
    events = m.setdefault("events", [])

    def at(pair, x):
        return round(float(pair[0]) + float(x) * (float(pair[1]) - float(pair[0])), 3)

    if "motor_failure" in spec:
        d = spec["motor_failure"]
        ev = {"type": "motor_failure", "robot": robots[0], "t_s": at(d["t_s"], u[0])}
        if u[1] >= float(d.get("all_motors_probability", 0.5)):
            ev["motor"] = 1 + int(u[2] * 4) % 4
        events.append(ev)
    for kind, slot, ri in (("link_loss", 3, 1), ("gnss_glitch", 5, 2), ("perception_dropout", 7, 3)):
        if kind in spec:
            d = spec[kind]
            ev = {"type": kind, "robot": robots[ri], "t_s": at(d["t_s"], u[slot]),
                  "duration_s": at(d["duration_s"], u[slot + 1])}
            if kind == "gnss_glitch":
                ev["failure"] = d.get("failure", "wrong")
            events.append(ev)
    if "link_model" in spec:
        d = spec["link_model"]
        lm = {"loss": at(d["loss"], u[9]), "latency_s": at(d["latency_s"], u[10]),
              "jitter_s": at(d["jitter_s"], u[11])}
        m.setdefault("robots", {}).setdefault("defaults", {})["link_model"] = lm
        for r in m["robots"].get("list") or []:
            r.pop("link_model", None)      # every link: the drawn model
    if "gusts" in spec:
        d = spec["gusts"]
        g = np.random.default_rng(rng.integers(2**63))    # own stream: the count does not shift the others
        wind = m.setdefault("world", {}).setdefault("wind", {})
        gusts = wind.setdefault("gusts", [])
        amp = float(d.get("amplitude_m_s", 3.0))
        for _ in range(int(d.get("count", 2))):
            b = float(g.uniform(0, 2 * np.pi))
            gusts.append({"t_s": _u(g, d["t_s"]), "duration_s": _u(g, d["duration_s"]),
                          "amplitude_m_s": [round(amp * math.cos(b), 3), round(amp * math.sin(b), 3), 0.0]})


def _first(events, cls):
    return next((e for e in sorted(events, key=lambda e: e.t_s) if isinstance(e, cls)), None)


def fault_columns(m: Mission) -> dict:
    """What faults the flight had, from the mission it flew (any grid, not only combined ones):
    the first event of each fault type (robot, time, amount), robot 1's link model, the truth's
    payload-mass and cable-length scales over the nominal values, wind and GNSS noise. `faults`
    lists the kinds present, ';'-separated."""
    row: dict = {}
    kinds = []
    ev = _first(m.events, MotorFailureEvent)
    if ev is not None:
        kinds.append("motor_failure")
        row.update(motor_failure_robot=ev.robot, motor_failure_motor="all" if ev.motor is None else ev.motor,
                   motor_failure_t_s=ev.t_s)
    for cls, name in ((LinkLossEvent, "link_loss"), (GnssGlitchEvent, "gnss_glitch"),
                      (PerceptionDropoutEvent, "perception_dropout")):
        ev = _first(m.events, cls)
        if ev is not None:
            kinds.append(name)
            row.update({f"{name}_robot": ev.robot, f"{name}_t_s": ev.t_s, f"{name}_duration_s": ev.duration_s})
    lm = m.robot(1).link_model
    if lm is not None:
        kinds.append("link_model")
        row.update(link_loss_rate=lm.loss, link_latency_s=lm.latency_s, link_jitter_s=lm.jitter_s)
    truth = m.world_truth()
    scale = truth.payload.mass_kg / m.payload.mass_kg
    row["payload_mass_scale"] = round(scale, 4)
    if abs(scale - 1.0) > 1e-9:
        kinds.append("payload_mass")
    cs = np.array([truth.robot(k).cable_length_m / m.robot(k).cable_length_m for k in range(1, m.robot_count + 1)])
    row.update(cable_scale_min=round(float(cs.min()), 4), cable_scale_max=round(float(cs.max()), 4))
    if np.any(np.abs(cs - 1.0) > 1e-9):
        kinds.append("cable_length")
    w = m.world.wind
    row.update(wind_beaufort="" if w.beaufort is None else w.beaufort, gusts=len(w.gusts),
               gnss_noise_m=m.sensors.gnss_noise_m)
    if w.beaufort or w.speed_m_s:
        kinds.append("wind")
    if w.gusts:
        kinds.append("gusts")
    row["faults"] = ";".join(kinds)
    return row


def first_failure(summary: dict) -> str:
    """The strict criterion that failed first ('' if the flight succeeded): of contact, robot_down
    and dropped the earliest by `failure_times_s` (ties in CRITERIA order), else released (the
    payload was not let go) or delivered; 'error' for a crash or an interrupted flight, 'other'
    for a mission criterion outside these (tension balance, p95, altitude)."""
    if summary.get("error") or summary.get("interrupted"):
        return "error"
    if summary.get("success"):
        return ""
    failed = " | ".join(summary.get("failed_criteria") or [])
    hit = {"contact": "collisions" in failed, "robot_down": "robots down" in failed,
           "dropped": "payload dropped" in failed}
    times = summary.get("failure_times_s") or {}
    timed = [(float(times[k]) if times.get(k) is not None else float("inf"), CRITERIA.index(k), k)
             for k, yes in hit.items() if yes]
    if timed:
        return min(timed)[2]
    if "not delivered" in failed:
        return "released" if not summary.get("released") else "delivered"
    return "other"
