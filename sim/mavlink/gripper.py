"""MAV_CMD_DO_GRIPPER answered as PX4's payload_deliverer (v1.14) answers it; the gripper is the
robot's cable hook.

PX4's gripper has no feedback sensor: a commanded action is "done" PD_GRIPPER_TO after it
started. Its acks, in order:
- no gripper on the vehicle: FAILED;
- the hook already in the asked state (closed at start, as PX4 grabs on init): ACCEPTED at once;
- the same action already moving: TEMPORARILY_REJECTED (to the new request);
- a different action while one moves: CANCELLED to the first requester, then the new one runs;
- an action that is neither GRAB nor RELEASE: DENIED;
- otherwise IN_PROGRESS (progress 255: unknown) now, ACCEPTED (progress 0) to the requester
  PD_GRIPPER_TO later. The world acts then: release opens the hook (the cable goes slack),
  grab closes it (the cable is hooked if it reaches the payload).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

from pymavlink.dialects.v20 import common as mavlink

from protocol.mav_enums import MavResult

M = mavlink
PROGRESS_UNKNOWN = 255           # PX4 fills IN_PROGRESS acks' progress with UINT8_MAX

# an ack to send: (result, progress, requester) with requester = (link, system, component)
Requester = tuple[object, int, int]
GripperAck = tuple[int, int, Requester]


@dataclass
class _Job:
    release: bool
    due_s: float
    requester: Requester


class PayloadGripper:
    """One vehicle's gripper. `world(release)` is the hook's world action; `actuation_s`
    is PD_GRIPPER_TO."""

    def __init__(self, world: Optional[Callable[[bool], None]], actuation_s: float):
        self.world = world
        self.actuation_s = float(actuation_s)
        self.released = False            # the hook starts closed (PX4 grabs on init)
        self.job: Optional[_Job] = None
        self.last_error = ""

    def command(self, t_s: float, action_f: float, requester: Requester) -> list[GripperAck]:
        """The acks due now for a DO_GRIPPER with param2 = action_f."""
        if self.world is None:
            return [(MavResult.FAILED, 0, requester)]
        action = int(round(action_f)) if math.isfinite(action_f) else None
        acks: list[GripperAck] = []
        if self.job is not None:
            job_action = M.GRIPPER_ACTION_RELEASE if self.job.release else M.GRIPPER_ACTION_GRAB
            if action == job_action:
                return [(MavResult.TEMPORARILY_REJECTED, 0, requester)]
            acks.append((MavResult.CANCELLED, 0, self.job.requester))
            self.job = None
        if (action == M.GRIPPER_ACTION_GRAB and not self.released) or \
                (action == M.GRIPPER_ACTION_RELEASE and self.released):
            return acks + [(MavResult.ACCEPTED, 0, requester)]
        if action not in (M.GRIPPER_ACTION_GRAB, M.GRIPPER_ACTION_RELEASE):
            return acks + [(MavResult.DENIED, 0, requester)]
        self.job = _Job(action == M.GRIPPER_ACTION_RELEASE, t_s + self.actuation_s, requester)
        return acks + [(MavResult.IN_PROGRESS, PROGRESS_UNKNOWN, requester)]

    def update(self, t_s: float) -> list[GripperAck]:
        """The final ack of a job whose PD_GRIPPER_TO has run out (the world acts first);
        FAILED if the world action raised."""
        job = self.job
        if job is None or t_s + 1e-9 < job.due_s:
            return []
        self.job = None
        try:
            self.world(job.release)
        except Exception as err:
            self.last_error = f"gripper: {err}"
            return [(MavResult.FAILED, 0, job.requester)]
        self.released = job.release
        return [(MavResult.ACCEPTED, 0, job.requester)]
