"""Outer loops (the dissipative law and the baselines), the ruckig reference and the designed
formation. `make_controller(mission, robot)` picks the outer loop named by
`mission.controller.type`; baselines are imported lazily (flightstack/control/baselines.py)."""
from __future__ import annotations

import hashlib

from mission.schema import Mission

_DESIGN_CACHE: dict = {}


def design_for(mission: Mission, gains: dict):
    """FormationDesign of a mission (cached: every robot of a swarm shares the same numbers)."""
    from flightstack.control.design import formation_design
    key = (hashlib.sha1(mission.model_dump_json().encode()).hexdigest(), gains["k_ij"], gains["k_track"])
    d = _DESIGN_CACHE.get(key)
    if d is None:
        if len(_DESIGN_CACHE) > 64:
            _DESIGN_CACHE.clear()
        d = _DESIGN_CACHE[key] = formation_design(mission, gains["k_ij"], gains["k_track"])
    return d


def make_controller(mission: Mission, robot: int):
    """The OuterLoop robot `robot` (1-based) flies with."""
    from flightstack.control.dissipative import resolve_gains
    kind = mission.controller.type
    design = design_for(mission, resolve_gains(mission, robot))
    if kind == "dissipative":
        from flightstack.control.dissipative import DissipativeController
        return DissipativeController(mission, robot, design)
    if kind == "formation":
        from flightstack.control.baselines import FormationController
        return FormationController(mission, robot, design)
    if kind == "payload_leader":
        from flightstack.control.baselines import PayloadLeaderController
        return PayloadLeaderController(mission, robot, design)
    raise ValueError(f"unknown controller type {kind!r} (dissipative, formation, payload_leader)")


def make_reference(mission: Mission, robot: int = 1):
    """The ruckig reference generator (identical on every robot; `robot` only picks the design
    gains, which do not change the node offset)."""
    from flightstack.control.dissipative import resolve_gains
    from flightstack.control.reference import ReferenceGenerator
    d = design_for(mission, resolve_gains(mission, robot))
    return ReferenceGenerator(mission, d.node_offset_m)
