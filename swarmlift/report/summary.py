"""summary.json: the flight's figures of merit and its pass/fail verdict.

Definitions (also in mission/README.md, "Flight report"):
- carry window: recorded samples where the payload hangs clear of whatever is under it
  (bottom > `LIFTED_M` above the ground or the platform below it).
- tracking_error_m: |payload position - payload reference| over samples where the flight stacks
  publish a reference (the median over attached robots of each stack's payload reference, taken
  from its ruckig q_0(t)) and at least one cable is attached; {median, p95, max} in metres.
- transport window: samples from `controller.transport_start_s` on (the reference starts moving
  then: lift, carry, hold); before it the payload rests on the ground and its error is ~0.
- tracking_error_carry_m: tracking_error_m over the transport window only (what Fig. 5 compares).
- thrust_saturated_fraction: per robot, the share of transport-window samples in which some rotor
  is commanded at full speed (the mixer's output clipped at 1: thrust at the robot's hard cap;
  simulator truth); the swarm's figure is the max over robots. None when the world does not
  report it.
- neighbours_seen_mean: confirmed neighbour tracks per robot (each flight stack's own perception),
  averaged over robots and transport-window samples.
- tension_n[k]: mean and std of robot k's cable tension over the carry window while attached;
  taut_fraction: share of those samples with tension above TAUT_N.
- tension_balance: largest over smallest mean among robots attached for most of the window.
- robots_down: robots still hooked on that come within ROBOT_DOWN_M of the surface under them
  during the carry window (crashed, or dragged down by the load); fails the flight unless
  `success.allow_robot_down`.
- delivery target: payload-centre resting position of the last `lower` goal (xy of the goto
  before it, z = surface + half the payload height); delivered when the final payload position
  is within `success.delivery_tolerance_m` of it, the payload is at rest, it was not dropped,
  and (if the mission has a `release` goal) every cable is unhooked.
"""
from __future__ import annotations

import math

import numpy as np

from mission.schema import GotoGoal, LowerGoal, Mission, ReleaseGoal
from swarmlift.report.recorder import FlightData

LIFTED_M = 0.15        # payload bottom this far above its support = hanging
TAUT_N = 1.0           # a cable with more tension than this is taut
ROBOT_DOWN_M = 0.5     # a robot centre this close to its support while the payload hangs is down
AT_REST_M_S = 0.3


def payload_half_height_m(m: Mission) -> float:
    return m.payload.radius_m if m.payload.shape == "sphere" else 0.5 * m.payload.size_m[2]


def support_height_m(m: Mission, xy: np.ndarray) -> np.ndarray:
    """(T,) height of the surface under each (T, 2) point: ground 0 or a platform's top."""
    h = np.zeros(len(xy))
    for p in m.world.platforms:
        inside = (np.abs(xy[:, 0] - p.center_xy_m[0]) <= 0.5 * p.size_m[0]) & \
                 (np.abs(xy[:, 1] - p.center_xy_m[1]) <= 0.5 * p.size_m[1])
        h = np.where(inside, np.maximum(h, p.top_z_m), h)
    return h


def delivery_target_m(m: Mission) -> np.ndarray | None:
    """Where the payload centre should rest at the end (see module doc); None: no delivery goal."""
    xy = np.array(m.payload.start_m[:2], dtype=float)
    target = None
    for g in m.goals:
        if isinstance(g, GotoGoal):
            xy = np.array(g.position_m[:2], dtype=float)
            target = np.array(g.position_m, dtype=float)
        elif isinstance(g, LowerGoal):
            z = m.platform(g.platform).top_z_m if g.platform else float(g.altitude_m)
            target = np.array([xy[0], xy[1], z + payload_half_height_m(m)])
    return target


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(x.max())}


def _mean_finite(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else None


def _num(x):
    return None if x is None or not math.isfinite(x) else float(x)


def summarize(m: Mission, d: FlightData, *, seed: int, sim_time_s: float, wall_time_s: float,
              collisions: int, max_tilt_deg: float, events: list[dict], interrupted: bool = False,
              error: str | None = None, collision_events: list | None = None) -> dict:
    """The summary.json dict (success decided by `check_success`).

    collision_events: every counted contact as (t_s, i, j, kind) with 0-based robots (j < 0: not
    a robot); with it, contacts of a robot after an injected motor failure, all motors or one (a
    quadrotor with one of four motors out falls as well, PX4 has no motor-out control: that is the
    fault, not the system's failure), are left out of `collisions_healthy`, the figure the
    `allow_collisions` criterion checks."""
    T, n = len(d.t_s), d.n
    hh = payload_half_height_m(m)
    if T:
        clear = d.payload_pos_m[:, 2] - hh - support_height_m(m, d.payload_pos_m[:, :2])
    else:
        clear = np.zeros(0)
    window = clear > LIFTED_M
    any_att = d.attached.any(axis=1) if T else np.zeros(0, bool)

    err = d.tracking_error_m if T else np.zeros(0)
    err = np.where(any_att, err, np.nan)
    transport = d.t_s >= m.controller.transport_start_s - 1e-9 if T else np.zeros(0, bool)
    sat_frac = [_mean_finite(d.thrust_saturated[transport, i]) for i in range(n)] if T else [None] * n
    seen = d.neighbours_seen[transport] if T else np.zeros((0, n))

    robots = []
    means = {}
    for i in range(n):
        sel = window & d.attached[:, i] if T else np.zeros(0, bool)
        tn = d.tension_n[sel, i] if T else np.zeros(0)
        mean = float(tn.mean()) if len(tn) else None
        robots.append({"robot": i + 1,
                       "tension_n": {"mean": mean, "std": float(tn.std()) if len(tn) else None},
                       "taut_fraction": float((tn > TAUT_N).mean()) if len(tn) else None,
                       "thrust_saturated_fraction": sat_frac[i],
                       "attached_at_end": bool(d.attached[-1, i]) if T else None})
        if window.any() and sel.sum() >= 0.5 * window.sum() and mean:
            means[i] = mean
    balance = max(means.values()) / min(means.values()) if len(means) >= 2 else None

    # dropped: hanging clear (> 0.5 m) with nothing attached, or falling faster than 4 m/s
    dropped = bool(T and (np.any((clear > 0.5) & ~any_att) or np.any(d.payload_vel_m_s[:, 2] < -4.0)))

    # robots with a failed motor (any of them; mission event or MAVLink injection): from their
    # first failure on they are the fault itself
    failed_at: dict[int, float] = {}
    for e in events:
        if e.get("type") == "motor_failure" and "robot" in e:
            failed_at.setdefault(int(e["robot"]) - 1, float(e["t_s"]))
    healthy_t = None     # times of the contacts between healthy robots (None: not known)
    if collision_events is None:
        healthy_collisions = int(collisions)
    else:
        def _faulted(k, t):
            return k in failed_at and t >= failed_at[k]
        healthy_t = [float(t) for (t, i, j, _kind) in collision_events
                     if not _faulted(int(i), float(t)) and not (int(j) >= 0 and _faulted(int(j), float(t)))]
        healthy_collisions = len(healthy_t)

    # down: hooked on and within ROBOT_DOWN_M of the surface under it while the payload hangs
    # (a flying robot is at least a cable's drop above the payload; this is a crash or a drag-down)
    down = []
    if T and window.any():
        for i in range(n):
            sel = window & d.attached[:, i]
            if i in failed_at:
                sel = sel & (d.t_s < failed_at[i])
            if sel.any():
                h = d.robot_pos_m[sel, i, 2] - support_height_m(m, d.robot_pos_m[sel, i, :2])
                if float(h.min()) < ROBOT_DOWN_M:
                    down.append(i + 1)

    failure_times = _failure_times(d, window, clear, any_att, healthy_t, failed_at, down, m)

    target = delivery_target_m(m)
    final = d.payload_pos_m[-1] if T else None
    deliv_err = float(np.linalg.norm(final - target)) if (target is not None and T) else None
    needs_release = any(isinstance(g, ReleaseGoal) for g in m.goals)
    released = bool(T and not d.attached[-1].any())
    at_rest = bool(T and np.linalg.norm(d.payload_vel_m_s[-1]) < AT_REST_M_S)
    delivered = bool(deliv_err is not None and deliv_err <= m.success.delivery_tolerance_m and at_rest
                     and not dropped and (released or not needs_release))

    s = {
        "mission": m.name,
        "success": False,
        "failed_criteria": [],
        "delivered": delivered,
        "delivery_error_m": _num(deliv_err),
        "delivery_target_m": None if target is None else [float(v) for v in target],
        "final_payload_m": None if final is None else [float(v) for v in final],
        "released": released,
        "tracking_error_m": _stats(err),
        "tracking_error_carry_m": _stats(np.where(transport, err, np.nan)),
        "thrust_saturated_fraction": (None if all(f is None for f in sat_frac)
                                      else max(f for f in sat_frac if f is not None)),
        "neighbours_seen_mean": float(seen.mean()) if seen.size else None,
        "robots": robots,
        "tension_n": {str(r["robot"]): r["tension_n"] for r in robots},
        "tension_balance": _num(balance),
        "min_separation_m": _num(float(np.nanmin(d.min_separation_m))) if T else None,
        "max_tilt_deg": float(max_tilt_deg),
        "max_payload_altitude_m": float(d.payload_pos_m[:, 2].max()) if T else None,
        "collisions": int(collisions),
        "collisions_healthy": int(healthy_collisions),
        "motor_failed_robots": sorted(k + 1 for k in failed_at),
        "payload_dropped": dropped,
        "robots_down": down,
        "failure_times_s": failure_times,
        "sim_time_s": float(sim_time_s),
        "wall_time_s": float(wall_time_s),
        "realtime_factor": float(sim_time_s / wall_time_s) if wall_time_s > 0 else None,
        "seed": int(seed),
        "robot_count": n,
        "samples": T,
        "events": events,
        "interrupted": bool(interrupted),
    }
    if error:
        s["error"] = error
    ok, failed = check_success(m, s)
    s["success"], s["failed_criteria"] = ok, failed
    return s


def _failure_times(d: FlightData, window, clear, any_att, healthy_t, failed_at: dict, down: list,
                   m: Mission) -> dict:
    """When each timed strict criterion first failed (None: it did not, or no time is known):
    contact = the first counted contact between healthy robots, robot_down = the first sample
    a down robot was within ROBOT_DOWN_M of its support, dropped = the first dropped sample."""
    t_down = None
    for k in down:
        i = k - 1
        sel = window & d.attached[:, i] & (d.t_s < failed_at.get(i, np.inf))
        h = d.robot_pos_m[:, i, 2] - support_height_m(m, d.robot_pos_m[:, i, :2])
        hit = np.flatnonzero(sel & (h < ROBOT_DOWN_M))
        if hit.size:
            t_down = float(d.t_s[hit[0]]) if t_down is None else min(t_down, float(d.t_s[hit[0]]))
    drop = np.flatnonzero(((clear > 0.5) & ~any_att) | (d.payload_vel_m_s[:, 2] < -4.0)) if len(d.t_s) else []
    return {"contact": min(healthy_t) if healthy_t else None, "robot_down": t_down,
            "dropped": float(d.t_s[drop[0]]) if len(drop) else None}


def check_success(m: Mission, s: dict) -> tuple[bool, list[str]]:
    """The mission's `success` criteria against a summary; returns (ok, failed criteria)."""
    c = m.success
    failed = []
    if s["interrupted"]:
        failed.append("interrupted")
    if s.get("error"):
        failed.append(f"error: {s['error']}")
    if c.require_delivery and not s["delivered"]:
        failed.append(f"not delivered (error {s['delivery_error_m']} m, tolerance {c.delivery_tolerance_m} m, "
                      f"released {s['released']})")
    n_coll = s.get("collisions_healthy", s["collisions"])
    if not c.allow_collisions and n_coll > 0:
        failed.append(f"{n_coll} collisions")
    if not c.allow_payload_drop and s["payload_dropped"]:
        failed.append("payload dropped")
    if not c.allow_robot_down and s.get("robots_down"):
        failed.append(f"robots down while the payload hung: {s['robots_down']}")
    if c.max_tilt_deg is not None and s["max_tilt_deg"] > c.max_tilt_deg:
        failed.append(f"max tilt {s['max_tilt_deg']:.1f} deg > {c.max_tilt_deg} deg")
    p95 = s["tracking_error_m"]["p95"]
    if c.max_tracking_error_p95_m is not None and (p95 is None or p95 > c.max_tracking_error_p95_m):
        failed.append(f"tracking error p95 {p95} m > {c.max_tracking_error_p95_m} m")
    alt = s["max_payload_altitude_m"]
    if c.min_altitude_m is not None and (alt is None or alt < c.min_altitude_m):
        failed.append(f"payload reached {alt} m < {c.min_altitude_m} m")
    bal = s["tension_balance"]
    if c.max_tension_balance is not None and (bal is None or bal > c.max_tension_balance):
        failed.append(f"tension balance {bal} > {c.max_tension_balance}")
    return (not failed), failed
