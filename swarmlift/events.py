"""Mission events during a lockstep flight: release, motor_failure, link_loss, perception_dropout,
join. `EventScheduler` fires each event once when simulated time reaches it and keeps the log
that goes into summary.json ("events": what happened and when).

How each event acts (see mission/README.md, "Events"):
- release: the robot's flight stack is told (`agent.on_event(event)`); a stack that accepts
  (returns True) opens its gripper through MAVLink (MAV_CMD_DO_GRIPPER -> endpoint -> world).
  Otherwise, or if the cable is still hooked `RELEASE_GRACE_S` later, the world's gripper opens.
- motor_failure: `world.fail_motor(i, motor)` (the stack is not told: it must notice).
- link_loss: no MAVLink bytes in either direction for `duration_s` (`LinkGate`).
- perception_dropout: the robot's LiDAR and camera deliver nothing for `duration_s`
  (the load cell keeps working).
- join: the stack is told (it flies in, low enough for its cable to reach) and the robot's
  cable is hooked to the payload (`world.attach_cable`) once it reaches: while the robot's hook is further from its anchor than the cable is
  long, the join waits ("join_waiting" in the log, retried every update) for up to JOIN_WAIT_S,
  then gives up ("join_failed"); a stretched cord is never hooked.
"""
from __future__ import annotations

from dataclasses import dataclass, field

RELEASE_GRACE_S = 1.0
JOIN_WAIT_S = 30.0


class LinkGate:
    """Wraps the companion end of a byte transport; while closed, bytes are lost both ways
    (writes dropped, arriving bytes read and discarded), like a cut telemetry radio."""

    def __init__(self, inner):
        self.inner = inner
        self.open = True
        self.dropped_bytes = 0

    def write(self, data: bytes) -> None:
        if self.open:
            self.inner.write(data)
        else:
            self.dropped_bytes += len(data)

    def read(self, max_bytes=None) -> bytes:
        data = self.inner.read() if max_bytes is None else self.inner.read(max_bytes)
        if self.open:
            return data
        self.dropped_bytes += len(data)
        return b""

    def close(self) -> None:
        close = getattr(self.inner, "close", None)
        if close:
            close()


@dataclass
class _Timer:
    until_s: float
    kind: str
    robot: int


@dataclass
class EventScheduler:
    """Fires `mission.events` in time order against a `FlightContext`-like object providing
    world, agents (list), gates (list of LinkGate), perception_off (list of bool)."""
    events: list
    log: list = field(default_factory=list)

    def __post_init__(self):
        self._pending = sorted(self.events, key=lambda e: e.t_s)
        self._timers: list[_Timer] = []
        self._release_checks: list[tuple[float, int]] = []
        self._joins: list[tuple] = []          # (robot, t_s first tried, event): waiting for reach

    def note(self, t_s: float, kind: str, robot: int | None = None, **info) -> None:
        entry = {"t_s": round(float(t_s), 4), "type": kind}
        if robot is not None:
            entry["robot"] = int(robot)
        entry.update(info)
        self.log.append(entry)

    def update(self, t_s: float, ctx) -> None:
        while self._pending and self._pending[0].t_s <= t_s + 1e-9:
            self._fire(t_s, self._pending.pop(0), ctx)
        for tm in [tm for tm in self._timers if tm.until_s <= t_s + 1e-9]:
            self._timers.remove(tm)
            i = tm.robot - 1
            if tm.kind == "link_loss":
                ctx.gates[i].open = True
                self.note(t_s, "link_restored", tm.robot)
            else:
                ctx.perception_off[i] = False
                self.note(t_s, "perception_restored", tm.robot)
        for item in list(self._joins):
            k, t0, ev = item
            if ctx.world.attach_cable(k - 1) is not False:
                self._joins.remove(item)
                self.note(t_s, "join", k, waited_s=round(t_s - t0, 3))
            elif t_s - t0 >= JOIN_WAIT_S:
                self._joins.remove(item)
                self.note(t_s, "join_failed", k, reason="cable does not reach the payload",
                          span_m=round(ctx.world.cable_span_m(k - 1), 3))
        for due, k in [c for c in self._release_checks if c[0] <= t_s + 1e-9]:
            self._release_checks.remove((due, k))
            if ctx.world.state().attached[k - 1]:
                ctx.world.release_cable(k - 1)
                self.note(t_s, "gripper_forced", k, reason=f"still hooked {RELEASE_GRACE_S} s after the release event")

    def _tell_agent(self, ctx, ev) -> bool:
        hook = getattr(ctx.agents[ev.robot - 1], "on_event", None) if ctx.agents else None
        return bool(hook(ev)) if hook is not None else False

    def _fire(self, t_s: float, ev, ctx) -> None:
        k, i = ev.robot, ev.robot - 1
        if ev.type == "release":
            if self._tell_agent(ctx, ev):
                self.note(t_s, "release", k, by="flight stack (MAVLink gripper)")
                self._release_checks.append((t_s + RELEASE_GRACE_S, k))
            else:
                ctx.world.release_cable(i)
                self.note(t_s, "release", k, by="world gripper")
        elif ev.type == "motor_failure":
            ctx.world.fail_motor(i, ev.motor)
            self.note(t_s, "motor_failure", k, motor=ev.motor if ev.motor is not None else "all")
        elif ev.type == "link_loss":
            ctx.gates[i].open = False
            self._timers.append(_Timer(t_s + ev.duration_s, "link_loss", k))
            self.note(t_s, "link_loss", k, duration_s=ev.duration_s)
        elif ev.type == "perception_dropout":
            ctx.perception_off[i] = True
            self._timers.append(_Timer(t_s + ev.duration_s, "perception_dropout", k))
            self.note(t_s, "perception_dropout", k, duration_s=ev.duration_s)
        elif ev.type == "join":
            self._tell_agent(ctx, ev)                   # the stack flies in to hook up
            if ctx.world.attach_cable(i) is False:
                self._joins.append((k, t_s, ev))
                self.note(t_s, "join_waiting", k, span_m=round(ctx.world.cable_span_m(i), 3))
            else:
                self.note(t_s, "join", k)
        else:  # the schema makes this unreachable
            raise ValueError(f"unknown event type {ev.type!r}")
