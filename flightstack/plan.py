"""One robot's plan: what its flight stack derives from the mission, computed once per robot.

`build_plan(mission, robot)` resolves the gains, computes the formation design and the numbers
the agent, the reference and the outer loop need (slot, take-off altitude, perception range,
nominal tension shares, reactions). The plan is handed to `make_reference(plan)`,
`make_controller(plan)` and the `Agent`; none of them computes the design again. It is the one
place the flight stack reads the mission from, and it reads only the robot's view of it
(`Mission.robot_view(robot)`: nominal values, no `truth`, the others as the swarm's nominal, only
its own planned events); `plan.mission` IS that view (the perception facade and the outer loops
read their own tunables from it), so nothing in the flight stack can reach the world's truth.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping, Optional

import numpy as np

from flightstack.control.design import FormationDesign, formation_design
from flightstack.control.dissipative import resolve_gains
from mission.schema import Mission


def _frozen(a) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class RobotPlan:
    """Robot `robot`'s (1-based) view of the mission, fixed for the flight (ENU, SI)."""
    mission: Mission                      # mission.robot_view(robot): what this robot is told
    robot: int
    gains: Mapping[str, float]            # resolved: defaults < mission.controller.gains < robot's own
    design: FormationDesign               # the swarm's designed formation (same on every robot)
    slot_offset_m: np.ndarray             # (3,) design robot centre minus payload centre
    takeoff_alt_m: float                  # AUTO.TAKEOFF target: just below the taut-cable altitude
    perception_range_m: float             # this robot's LiDAR range
    cable_length_m: float
    attached_at_start: bool               # cable hooked at start (False: may join later)
    epoch_unix_s: float                   # GNSS time of mission t = 0
    control_rate_hz: float
    fall_release_speed_m_s: Optional[float]   # release the cable when sinking faster (None: never)
    fall_release_tilt_deg: Optional[float]    # ... or when tilted more than this (None: never)
    offboard_reentry: bool                # re-enter OFFBOARD after an autopilot failsafe
    offboard_reentry_fast: bool           # ... at the own telemetry's return after a gap > COM_OF_LOSS_T
    offboard_reentry_warm: bool           # ... the outer loop resumed warm (OuterLoop.resume), not reset
    controller_type: str                  # mission.controller.type
    nominal_tension_n: tuple              # (value before any event, ((t_s, value from t_s on), ...))

    @property
    def index(self) -> int:
        """Array index i = k - 1."""
        return self.robot - 1

    @property
    def bearing_rad(self) -> float:
        """Design direction of this robot seen from the payload."""
        return float(self.design.azimuth_rad[self.index])

    @property
    def design_radius_m(self) -> float:
        """Design horizontal hook-to-hook distance r_i."""
        return float(self.design.radius_m[self.index])

    def nominal_tension_at(self, t_s: float) -> float:
        """This robot's planned cable tension at mission time t_s (changes only at planned events)."""
        value, changes = self.nominal_tension_n
        for t_k, v_k in changes:
            if t_k > t_s:
                break
            value = v_k
        return value


def build_plan(mission: Mission, robot: int) -> RobotPlan:
    """The plan of robot `robot` (1-based): the only place the formation design is computed.
    `mission` may be the full mission or robot's view of it; the plan is built from the view."""
    if not 1 <= robot <= mission.robot_count:
        raise ValueError(f"robot must be 1..{mission.robot_count}, got {robot}")
    mission = mission.robot_view(robot)
    c = mission.controller
    r = mission.robot(robot)
    gains = resolve_gains(mission, robot)
    d = formation_design(mission, gains["k_ij"], gains["k_track"])
    i = robot - 1
    slot = _frozen([d.radius_m[i] * math.cos(d.azimuth_rad[i]), d.radius_m[i] * math.sin(d.azimuth_rad[i]),
                    d.robot_altitude_above_payload_m(i)])
    z_pay = max(mission.payload.start_m[2], d.half_height_m)
    return RobotPlan(
        mission=mission, robot=robot, gains=MappingProxyType(dict(gains)), design=d, slot_offset_m=slot,
        takeoff_alt_m=float(z_pay + slot[2] - c.takeoff_slack_m),
        perception_range_m=float(r.perception_range_m or mission.sensors.lidar_range_m),
        cable_length_m=float(r.cable_length_m), attached_at_start=bool(r.attached),
        epoch_unix_s=float(c.epoch_unix_s), control_rate_hz=float(c.control_rate_hz),
        fall_release_speed_m_s=None if c.fall_release_speed_m_s is None else float(c.fall_release_speed_m_s),
        fall_release_tilt_deg=None if c.fall_release_tilt_deg is None else float(c.fall_release_tilt_deg),
        offboard_reentry=bool(c.offboard_reentry), offboard_reentry_fast=bool(c.offboard_reentry and c.offboard_reentry_fast),
        offboard_reentry_warm=bool(c.offboard_reentry and c.offboard_reentry_warm), controller_type=str(c.type),
        nominal_tension_n=d.nominal_tension_schedule(i))
