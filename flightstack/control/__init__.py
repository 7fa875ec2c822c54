"""Outer loops (the dissipative law and the baselines), the ruckig reference and the designed
formation. Both factories take the robot's plan (flightstack/plan.py), which holds the one
formation design: `make_controller(plan)` builds the outer loop named by the mission's
controller type with `plan.design`, `make_reference(plan)` the reference with its node offset.
Baselines are imported lazily (flightstack/control/baselines.py)."""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from flightstack.control.reference import ReferenceGenerator
    from flightstack.control.types import OuterLoop
    from flightstack.plan import RobotPlan


def make_controller(plan: "RobotPlan") -> "OuterLoop":
    """The OuterLoop robot `plan.robot` flies with, built on `plan.design`."""
    kind = plan.controller_type
    if kind in ("dissipative", "dissipative_paper"):     # one law; dissipative_paper: no additions
        from flightstack.control.dissipative import DissipativeController
        return DissipativeController(plan.mission, plan.robot, plan.design)
    if kind == "formation":
        from flightstack.control.baselines import FormationController
        return FormationController(plan.mission, plan.robot, plan.design)
    if kind == "payload_leader":
        from flightstack.control.baselines import PayloadLeaderController
        return PayloadLeaderController(plan.mission, plan.robot, plan.design)
    raise ValueError(f"unknown controller type {kind!r} (dissipative, dissipative_paper, formation, payload_leader)")


def make_reference(plan: "RobotPlan") -> "ReferenceGenerator":
    """The ruckig reference generator (identical on every robot: the node offset is the swarm's)."""
    from flightstack.control.reference import ReferenceGenerator
    return ReferenceGenerator(plan.mission, plan.design.node_offset_m)
