"""COMMAND_LONG bookkeeping: ack matching, IN_PROGRESS, timeouts and retries.

Modelled on MAVSDK's command sender: one command per MAV_CMD id is in flight at a time (a
COMMAND_ACK carries only the command id, so two in-flight commands with the same id could not
be told apart); later ones with the same id queue behind it. A command that gets no ack within
`timeout_s` is re-sent (confirmation field counting up) up to `retries` times, then finishes
with `timed_out`. An IN_PROGRESS ack keeps it pending (no more re-sends) with the longer
`in_progress_timeout_s`. `rtt_s` is the smoothed time from a command's first transmission to its
first ack (TCP's SRTT, 1/8 gain; re-sent commands are not sampled). All times are the caller's `now_s` (sim time in lockstep), so the
behaviour is deterministic.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Callable

from protocol.mav_enums import MavResult

from .base import PendingCommand


@dataclass
class _Work:
    pending: PendingCommand
    params: tuple                       # seven floats, param1..param7
    deadline_s: float = math.inf        # next timeout (set when sent)
    in_progress: bool = False
    timed: bool = False                 # its round trip has been sampled


class CommandSender:
    """Sends commands through `send(command_id, params, confirmation)` and resolves acks."""

    def __init__(self, send: Callable[[int, tuple, int], None], *, timeout_s: float = 0.5,
                 retries: int = 3, in_progress_timeout_s: float = 3.0):
        self._send = send
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.in_progress_timeout_s = float(in_progress_timeout_s)
        self._queues: dict[int, deque[_Work]] = {}
        self.unmatched_acks = 0         # acks for commands we are not waiting for
        self.rtt_s = math.nan           # smoothed command -> first ack time (NaN: none yet)

    def submit(self, now_s: float, name: str, command_id: int, params) -> PendingCommand:
        p = [float("nan") if v is None else float(v) for v in params]
        p += [0.0] * (7 - len(p))
        pc = PendingCommand(name=name, sent_t_s=now_s, command_id=int(command_id))
        w = _Work(pc, tuple(p[:7]))
        q = self._queues.setdefault(int(command_id), deque())
        q.append(w)
        if len(q) == 1:
            self._transmit(now_s, w)
        return pc

    def _transmit(self, now_s: float, w: _Work) -> None:
        pc = w.pending
        self._send(pc.command_id, w.params, pc.attempts)   # confirmation = 0, 1, 2, ...
        if pc.attempts == 0:
            pc.sent_t_s = now_s
        pc.attempts += 1
        w.deadline_s = now_s + self.timeout_s

    def _finish(self, now_s: float, command_id: int) -> None:
        q = self._queues[command_id]
        q.popleft()
        if q:
            self._transmit(now_s, q[0])
        else:
            del self._queues[command_id]

    def on_ack(self, now_s: float, command_id: int, result: int, progress: int) -> None:
        q = self._queues.get(int(command_id))
        if not q:
            self.unmatched_acks += 1
            return
        w = q[0]
        pc = w.pending
        if pc.attempts == 1 and not w.timed:        # Karn: a re-sent command's ack is ambiguous
            w.timed = True
            self.note_round_trip(now_s - pc.sent_t_s)
        if result == MavResult.IN_PROGRESS:
            w.in_progress = True
            pc.result = result
            pc.progress = int(progress)
            w.deadline_s = now_s + self.in_progress_timeout_s
            return
        pc.result = int(result)
        pc.done = True
        self._finish(now_s, command_id)

    def note_round_trip(self, sample_s: float) -> None:
        """One round-trip sample (an ack, a TIMESYNC echo) into the smoothed `rtt_s`."""
        self.rtt_s = sample_s if self.rtt_s != self.rtt_s else 0.875 * self.rtt_s + 0.125 * sample_s

    def update(self, now_s: float) -> None:
        """Re-send or time out commands whose ack is overdue."""
        for command_id in list(self._queues):
            w = self._queues[command_id][0]
            if now_s < w.deadline_s:
                continue
            pc = w.pending
            if not w.in_progress and pc.attempts <= self.retries:
                self._transmit(now_s, w)
                continue
            pc.done = True
            pc.timed_out = True
            pc.error = "no final COMMAND_ACK after %d transmission(s)" % pc.attempts
            self._finish(now_s, command_id)

    def fail_all(self, reason: str) -> None:
        """Finish everything (link closed)."""
        for q in self._queues.values():
            for w in q:
                w.pending.done = True
                w.pending.error = reason
        self._queues.clear()

    @property
    def in_flight(self) -> int:
        return sum(len(q) for q in self._queues.values())
