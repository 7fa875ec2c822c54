"""A mission's time base shifted later: every absolute mission time moves by the same `shift_s`.

Absolute mission times are `duration_s`, `controller.transport_start_s` (the shared GNSS time at
which every stack's reference q_0(t) starts), each event's `t_s` and each wind gust's `t_s`;
durations (hold goals, link losses, gusts' lengths) and all other fields are unchanged. Used by
`swarmlift fly --autopilot px4` (docs/PX4.md, "Mission timing on PX4"): real PX4 needs longer
than the PX4-style model to be airborne, so the whole mission starts later for every robot alike.
"""
from __future__ import annotations

from mission.schema import Mission


def shift_time_base(mission: Mission, shift_s: float) -> Mission:
    """`mission` with every absolute time `shift_s` (>= 0) later (see the module docstring)."""
    if not shift_s >= 0:
        raise ValueError(f"shift_s: must be >= 0, got {shift_s!r}")
    if shift_s == 0:
        return mission
    d = mission.model_dump(by_alias=True)
    d["duration_s"] += shift_s
    d["controller"]["transport_start_s"] += shift_s
    for ev in d["events"]:
        ev["t_s"] += shift_s
    for g in d["world"]["wind"]["gusts"]:
        g["t_s"] += shift_s
    return Mission.model_validate(d)
