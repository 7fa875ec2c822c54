"""The world side of a mission's events (mission/README.md, "Events") and the flight's event log.

`MissionEvents` fires `mission.events` once each, in time order, when simulated time reaches
them, and keeps the log that goes into summary.json ("events"):
- release: the robot's flight stack is told (a `StackNotice`; the runner hands it to the stack
  and returns its answer). Accepted: the stack opens its gripper through MAVLink
  (MAV_CMD_DO_GRIPPER -> endpoint -> `gripper`); if the cable is still hooked RELEASE_GRACE_S
  later the world's gripper opens ("gripper_forced"). Refused (or nobody to tell): the world's
  gripper opens at once.
- motor_failure: `fail_motor` (-> `world.fail_motor(i, motor)`, the action MAV_CMD_INJECT_FAILURE
  takes too); the stack is not told, it must notice.
- link_loss: the robot's `LinkGate` is cut for `duration_s`: every frame entering the link either
  way is lost (frames already in flight still arrive).
- link_degrade: the robot's `LinkGate` has the event's `link_model` instead of its own for
  `duration_s` (one mechanism: link_loss is the degradation to `protocol.link_model.CUT`).
- perception_dropout: `perception_off[i]` for `duration_s` (the swarm delivers only the load cell).
- gnss_glitch: the robot's GNSS fault (`StateEstimator.set_gnss_fault`, the state
  MAV_CMD_INJECT_FAILURE on the GPS sets) for `duration_s`, then OK; a world without the
  simulated autopilot (PX4 SITL/HIL) logs "gnss_glitch_skipped" (inject over MAVLink there).
- join: the stack is told (it flies in, low enough for its cable to reach); the cable is hooked
  (`world.attach_cable`) once it reaches: while the hook is further from its anchor than the
  cable is long the join waits ("join_waiting", retried every update) for up to JOIN_WAIT_S,
  then gives up ("join_failed"); a stretched cord is never hooked.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as M

from mission.schema import (
    Event,
    GnssGlitchEvent,
    JoinEvent,
    LinkDegradeEvent,
    LinkLossEvent,
    MotorFailureEvent,
    PerceptionDropoutEvent,
    ReleaseEvent,
)
from protocol.link_model import CUT, ModelledDatagramLink, ModelledLink

if TYPE_CHECKING:
    from sim.world import World

RELEASE_GRACE_S = 1.0
GNSS_FAILURE = {"ok": M.FAILURE_TYPE_OK, "off": M.FAILURE_TYPE_OFF, "stuck": M.FAILURE_TYPE_STUCK,
                "wrong": M.FAILURE_TYPE_WRONG}          # a gnss_glitch's MAVLink FAILURE_TYPE
JOIN_WAIT_S = 30.0


@dataclass(frozen=True)
class EventRecord:
    """One entry of the flight's event log (summary.json "events"): what happened and when."""
    t_s: float                      # simulated time, rounded to 0.1 ms as logged
    type: str                       # "release", "gripper_open", "link_loss", "collision", ...
    robot: int | None = None     # 1-based
    details: dict = field(default_factory=dict)

    @classmethod
    def at(cls, t_s: float, type: str, robot: int | None = None, **details) -> EventRecord:
        return cls(round(float(t_s), 4), type, None if robot is None else int(robot), details)

    def log_entry(self) -> dict:
        """The summary.json form: {"t_s", "type", ["robot"], details...}."""
        entry: dict = {"t_s": self.t_s, "type": self.type}
        if self.robot is not None:
            entry["robot"] = self.robot
        entry.update(self.details)
        return entry


TellableEvent = ReleaseEvent | JoinEvent


@dataclass(frozen=True)
class StackNotice:
    """A mission event robot `robot`'s flight stack is told about (release, join). The runner
    hands `event` to that stack (`agent.on_event(event) -> bool`) and returns the answer."""
    t_s: float
    robot: int                      # 1-based
    event: TellableEvent


Tell = Callable[[StackNotice], bool]


def nobody_listens(notice: StackNotice) -> bool:
    """The answer when no flight stack can be told (stacks in other processes): refused."""
    return False


LinkGate = ModelledLink                  # one robot's stack <-> autopilot link, with its link model
DatagramLinkGate = ModelledDatagramLink  # the same over a datagram transport (UDP)


@dataclass
class _Timer:
    until_s: float
    event: LinkLossEvent | LinkDegradeEvent | PerceptionDropoutEvent | GnssGlitchEvent
    token: int = 0                  # the link gate's degradation to restore


class MissionEvents:
    """Fires `events` against `world` and the robots' link gates (index i = robot i + 1)."""

    def __init__(self, events: Sequence[Event], world: World, gates: Sequence[LinkGate]):
        self.world = world
        self.gates = list(gates)
        self.perception_off = [False] * len(self.gates)
        self.log: list[EventRecord] = []
        self._pending = sorted(events, key=lambda e: e.t_s)
        self._timers: list[_Timer] = []
        self._release_checks: list[tuple[float, int]] = []     # (due t_s, robot)
        self._joins: list[tuple[int, float]] = []              # (robot, t_s first tried): waiting for reach

    def note(self, t_s: float, type: str, robot: int | None = None, **details) -> None:
        self.log.append(EventRecord.at(t_s, type, robot, **details))

    def gripper(self, i: int, release: bool) -> None:
        """The endpoints' gripper (MAV_CMD_DO_GRIPPER): release opens robot i's hook; closing it
        hooks the cable only if the cable reaches the payload."""
        if release:
            self.world.release_cable(i)
            self.note(self.world.t_s, "gripper_open", i + 1, by="MAVLink")
        else:
            hooked = self.world.attach_cable(i)
            self.note(self.world.t_s, "gripper_close", i + 1, by="MAVLink", hooked=hooked)

    # --- world faults: the mission's events and MAV_CMD_INJECT_FAILURE (sim.autopilot.failure_injection)
    def fail_motor(self, i: int, motor: int | None, by: str = "mission") -> None:
        """Robot i's motor 1..4 (None: all) stops."""
        self.world.fail_motor(i, motor)
        self.note(self.world.t_s, "motor_failure", i + 1, motor=motor if motor is not None else "all",
                  **({} if by == "mission" else {"by": by}))

    def restore_motor(self, i: int, motor: int | None, by: str) -> None:
        self.world.restore_motor(i, motor)
        self.note(self.world.t_s, "motor_restored", i + 1, motor=motor if motor is not None else "all", by=by)

    def cut_link(self, i: int, cut: bool, by: str) -> None:
        """Robot i's companion link lost (cut) or back, until told otherwise."""
        self.gates[i].open = not cut
        self.note(self.world.t_s, "link_loss" if cut else "link_restored", i + 1, by=by)

    def update(self, t_s: float, tell: Tell = nobody_listens) -> None:
        """Fire what is due at t_s (told events through `tell`), end finished link losses and
        dropouts, retry waiting joins, force grippers still hooked after a release."""
        while self._pending and self._pending[0].t_s <= t_s + 1e-9:
            self._fire(t_s, self._pending.pop(0), tell)
        for tm in [tm for tm in self._timers if tm.until_s <= t_s + 1e-9]:
            self._timers.remove(tm)
            k = tm.event.robot
            if isinstance(tm.event, (LinkLossEvent, LinkDegradeEvent)):
                self.gates[k - 1].restore(tm.token)
                self.note(t_s, "link_restored", k)
            elif isinstance(tm.event, GnssGlitchEvent):
                self.world.autopilot.est.set_gnss_fault(k - 1, GNSS_FAILURE["ok"])
                self.note(t_s, "gnss_restored", k)
            else:
                self.perception_off[k - 1] = False
                self.note(t_s, "perception_restored", k)
        for item in list(self._joins):
            k, t0 = item
            if self.world.attach_cable(k - 1):
                self._joins.remove(item)
                self.note(t_s, "join", k, waited_s=round(t_s - t0, 3))
            elif t_s - t0 >= JOIN_WAIT_S:
                self._joins.remove(item)
                self.note(t_s, "join_failed", k, reason="cable does not reach the payload",
                          span_m=round(self.world.cable_span_m(k - 1), 3))
        for due, k in [c for c in self._release_checks if c[0] <= t_s + 1e-9]:
            self._release_checks.remove((due, k))
            if self.world.state().attached[k - 1]:
                self.world.release_cable(k - 1)
                self.note(t_s, "gripper_forced", k, reason=f"still hooked {RELEASE_GRACE_S} s after the release event")

    def _fire(self, t_s: float, ev: Event, tell: Tell) -> None:
        k, i = ev.robot, ev.robot - 1
        if isinstance(ev, ReleaseEvent):
            if tell(StackNotice(t_s, k, ev)):
                self.note(t_s, "release", k, by="flight stack (MAVLink gripper)")
                self._release_checks.append((t_s + RELEASE_GRACE_S, k))
            else:
                self.world.release_cable(i)
                self.note(t_s, "release", k, by="world gripper")
        elif isinstance(ev, MotorFailureEvent):
            self.fail_motor(i, ev.motor)
        elif isinstance(ev, LinkLossEvent):
            self._timers.append(_Timer(t_s + ev.duration_s, ev, self.gates[i].degrade(CUT)))
            self.note(t_s, "link_loss", k, duration_s=ev.duration_s)
        elif isinstance(ev, LinkDegradeEvent):
            self._timers.append(_Timer(t_s + ev.duration_s, ev, self.gates[i].degrade(ev.link_model.params())))
            self.note(t_s, "link_degrade", k, duration_s=ev.duration_s, **ev.link_model.model_dump(exclude_defaults=True))
        elif isinstance(ev, PerceptionDropoutEvent):
            self.perception_off[i] = True
            self._timers.append(_Timer(t_s + ev.duration_s, ev))
            self.note(t_s, "perception_dropout", k, duration_s=ev.duration_s)
        elif isinstance(ev, GnssGlitchEvent):
            if self.world.autopilot is None:
                self.note(t_s, "gnss_glitch_skipped", k, reason="no simulated estimator (inject over MAVLink)")
            else:
                self.world.autopilot.est.set_gnss_fault(i, GNSS_FAILURE[ev.failure])
                self._timers.append(_Timer(t_s + ev.duration_s, ev))
                self.note(t_s, "gnss_glitch", k, duration_s=ev.duration_s, failure=ev.failure)
        elif isinstance(ev, JoinEvent):
            tell(StackNotice(t_s, k, ev))                     # the stack flies in to hook up
            if self.world.attach_cable(i):
                self.note(t_s, "join", k)
            else:
                self._joins.append((k, t_s))
                self.note(t_s, "join_waiting", k, span_m=round(self.world.cable_span_m(i), 3))
        else:  # the schema makes this unreachable
            raise TypeError(f"unknown event type {ev.type!r}")
