"""Mission phases of one robot's flight stack and the status it publishes for telemetry."""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from flightstack.control.types import ReferenceSample


class Phase(str, enum.Enum):
    INIT = "init"                  # waiting for heartbeat, position, GNSS clock, armable, EKF origin (ekf_origin)
    ARMING = "arming"
    TAKEOFF = "takeoff"            # AUTO.TAKEOFF to just below taut-cable altitude (or SlotTakeoff)
    OFFBOARD_START = "offboard_start"  # setpoint stream running, OFFBOARD requested
    TRANSPORT = "transport"        # the dissipative law at the control rate
    RELEASE = "release"            # gripper commanded open
    CLEAR = "clear"                # flying clear of the formation (position setpoints)
    HOLD_CLEAR = "hold_clear"      # clear, waiting for the land goal
    LAND = "land"                  # AUTO.LAND commanded
    FAILSAFE = "failsafe"          # the autopilot left OFFBOARD on its own: not fought
    LINK_LOST = "link_lost"        # no heartbeat: setpoint stream stopped
    DONE = "done"                  # landed (or disarmed)


@dataclass(slots=True)
class AgentStatus:
    """What the runner, the recorder and telemetry read (ENU, mission frame, SI). The runner reads
    `phase`, `position_ref_m`, `virtual_node_m`, `payload_ref_m` (each (3,) or None),
    `neighbours_seen`, `events` and `done`; the rest is telemetry."""
    robot: int
    attached: bool                                    # cable hooked on (as this stack believes)
    phase: Phase = Phase.INIT
    t_mission_s: float = float("nan")
    mode: str = "UNKNOWN"                             # the autopilot's flight mode (link telemetry)
    goal: str = "wait"                                # the reference's current goal kind
    reference: Optional[ReferenceSample] = None
    payload_ref_m: Optional[np.ndarray] = None
    position_ref_m: Optional[np.ndarray] = None       # this robot's design slot under the reference
    virtual_node_m: Optional[np.ndarray] = None
    tension_n: float = float("nan")
    tension_nominal_n: float = float("nan")
    a_cmd_m_s2: Optional[np.ndarray] = None
    saturated: bool = False
    neighbours_seen: int = 0                          # confirmed neighbour tracks in this tick's perception
    ekf_origin_offset_m: float = float("nan")         # autopilot's EKF origin to the mission home (ekf_origin check/set)
    events: list[tuple[float, str]] = field(default_factory=list)   # (t_s, text): phase changes, reactions

    @property
    def done(self) -> bool:
        """The stack has finished (landed or disarmed): the runner may stop."""
        return self.phase == Phase.DONE
