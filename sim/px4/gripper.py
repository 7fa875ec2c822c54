"""The payload gripper on a real PX4's companion link (PX4 v1.12 has no MAVLink gripper).

A real PX4 v1.12 does not act on MAV_CMD_DO_GRIPPER, so the gripper is modelled as a peripheral on
the robot's companion link, as a MAVLink-driven release servo next to the companion computer
would be: `GripperTap` wraps the stack's link to its PX4 and, for every COMMAND_LONG
MAV_CMD_DO_GRIPPER the stack sends to its own vehicle (target_system = the robot's sysid),
calls `on_gripper(release)` (Px4Swarm: MissionEvents.gripper, which opens or closes the world's
hook and logs "gripper_open" / "gripper_close"). The frame still goes on to PX4, whose answer
(if any) the stack gets as before; the tap sends nothing. It sits inside the mission's LinkGate,
so a cut link cuts the gripper too.
"""
from __future__ import annotations

import math

from collections.abc import Callable

from pymavlink.dialects.v20 import common as M

_ACTIONS = (M.GRIPPER_ACTION_RELEASE, M.GRIPPER_ACTION_GRAB)


class GripperTap:
    """A datagram transport that passes everything through and watches outgoing DO_GRIPPER."""

    def __init__(self, inner, sysid: int, on_gripper: Callable[[bool], None]):
        self.inner, self.sysid, self.on_gripper = inner, int(sysid), on_gripper
        self._parser = M.MAVLink(None)
        self._parser.robust_parsing = True
        self._released: bool | None = None

    def read_datagrams(self, max_bytes: int | None = None) -> list[bytes]:
        return self.inner.read_datagrams(max_bytes)

    def read(self, max_bytes: int | None = None) -> bytes:
        return b"".join(self.read_datagrams(max_bytes))

    def write(self, data: bytes) -> None:
        for msg in self._parser.parse_buffer(data) or []:
            if (msg.get_type() == "COMMAND_LONG" and msg.command == M.MAV_CMD_DO_GRIPPER
                    and msg.target_system == self.sysid and math.isfinite(msg.param2)
                    and int(msg.param2) in _ACTIONS):
                release = int(msg.param2) == M.GRIPPER_ACTION_RELEASE
                if release != self._released:         # a retried command acts once
                    self._released = release
                    self.on_gripper(release)
        self.inner.write(data)

    def close(self) -> None:
        self.inner.close()
