"""Formation-centre reference q_0(t) from the mission goals, generated online with ruckig.

Every robot runs its own copy. It must produce the same q_0(t) on every robot without
communication, so it depends only on the mission and on the shared GNSS clock: ruckig is
stepped with a fixed `delta_time` = 1 / controller.control_rate_hz from the mission's start
state, starting at mission time `controller.transport_start_s`; `sample(t)` advances it to the
last step not after t (catching up in fixed steps if the caller was late). Same mission + same
clock -> bit-identical reference on every robot.

Goals are PAYLOAD targets (payload centre, mission frame) fed to ruckig one at a time (never
its waypoint mode): lift (to an altitude), goto, hold (a duration), lower (payload bottom onto
a platform top or onto `altitude_m`), release and land (markers the agent acts on). The node
layer sits `FormationDesign.node_offset_m` above the payload reference:
q_0 = payload_ref + node_offset e_z (cable geometry + controller.node_height_m, design.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from ruckig import InputParameter, OutputParameter, Result, Ruckig

from flightstack.control.design import payload_half_height_m
from flightstack.control.types import ReferenceSample
from mission.schema import (GotoGoal, HoldGoal, LandGoal, LiftGoal, LowerGoal, Mission,
                            ReleaseGoal)

MAX_SPEED_M_S = 1.6          # the paper's maximum transport speed
LOWER_SPEED_M_S = 0.5        # final descent onto the platform


@dataclass
class GoalStatus:
    index: int                   # index into mission.goals; len(goals) once all are done
    kind: str                    # "wait", "lift", "goto", "hold", "lower", "release", "land", "done"
    release_reached: bool        # the release goal has been reached
    release_t_s: float           # mission time it was reached (nan before)
    land_reached: bool


class ReferenceGenerator:
    """q_0(t) and the payload reference for one mission (deterministic, see module doc)."""

    def __init__(self, mission: Mission, node_offset_m: float):
        c = mission.controller
        self.mission = mission
        self.dt_s = 1.0 / c.control_rate_hz
        self.t0_s = c.transport_start_s
        self.node_offset_m = float(node_offset_m)
        self._off = np.array([0.0, 0.0, self.node_offset_m])
        self.v_max = min(c.max_speed_m_s, MAX_SPEED_M_S)
        self.a_max = c.max_accel_m_s2
        self.j_max = c.max_jerk_m_s3
        self.half_h = payload_half_height_m(mission)
        p = np.array(mission.payload.start_m, dtype=float)
        p[2] = max(p[2], self.half_h)
        self._otg = Ruckig(3, self.dt_s)
        self._inp = InputParameter(3)
        self._out = OutputParameter(3)
        self._pos = p.copy()
        self._vel = np.zeros(3)
        self._acc = np.zeros(3)
        self._inp.current_position = p.tolist()
        self._inp.current_velocity = [0.0] * 3
        self._inp.current_acceleration = [0.0] * 3
        self._step = 0                      # ruckig steps taken
        self._goal = -1                     # index of the goal being executed (-1: not started)
        self._moving = False
        self._hold_left = 0
        self.status = GoalStatus(-1, "wait", False, float("nan"), False)

    # -- goal sequencing ---------------------------------------------------------------
    def _surface_m(self, g: LowerGoal) -> float:
        if g.platform is not None:
            return self.mission.platform(g.platform).top_z_m
        return float(g.altitude_m)

    def _start_move(self, target: np.ndarray, v_max: float) -> None:
        d = target - self._pos
        dist = float(np.linalg.norm(d))
        if dist < 1e-9:
            self._moving = False
            return
        share = np.maximum(np.abs(d) / dist, 1e-3)    # straight line, speed <= v_max
        inp = self._inp
        inp.target_position = target.tolist()
        inp.target_velocity = [0.0] * 3
        inp.target_acceleration = [0.0] * 3
        inp.max_velocity = (v_max * share).tolist()
        inp.max_acceleration = (self.a_max * share).tolist()
        inp.max_jerk = (self.j_max * share).tolist()
        self._moving = True

    def _next_goal(self, t_s: float) -> None:
        """Advance to the next goal; markers (release/land) complete at once."""
        goals = self.mission.goals
        while True:
            self._goal += 1
            if self._goal >= len(goals):
                self.status.index, self.status.kind = len(goals), "done"
                return
            g = goals[self._goal]
            self.status.index = self._goal
            self.status.kind = g.type
            if isinstance(g, LiftGoal):
                self._start_move(np.array([self._pos[0], self._pos[1], g.altitude_m]), self.v_max)
            elif isinstance(g, GotoGoal):
                self._start_move(np.array(g.position_m, dtype=float), self.v_max)
            elif isinstance(g, LowerGoal):
                z = self._surface_m(g) + self.half_h
                self._start_move(np.array([self._pos[0], self._pos[1], z]), min(self.v_max, LOWER_SPEED_M_S))
            elif isinstance(g, HoldGoal):
                self._moving = False
                self._hold_left = int(round(g.duration_s / self.dt_s))
            elif isinstance(g, ReleaseGoal):
                self.status.release_reached = True
                self.status.release_t_s = t_s
                continue
            elif isinstance(g, LandGoal):
                self.status.land_reached = True
                continue
            if self._moving or self._hold_left > 0:
                return

    def _advance_one(self) -> None:
        t_next = self.t0_s + (self._step + 1) * self.dt_s
        if self._goal < 0:
            self._next_goal(self.t0_s)
        if self._moving:
            res = self._otg.update(self._inp, self._out)
            if res not in (Result.Working, Result.Finished):
                raise RuntimeError(f"ruckig failed on goal {self._goal}: {res}")
            self._pos = np.array(self._out.new_position)
            self._vel = np.array(self._out.new_velocity)
            self._acc = np.array(self._out.new_acceleration)
            self._out.pass_to_input(self._inp)
            if res == Result.Finished:
                self._moving = False
                self._vel[:] = 0.0
                self._acc[:] = 0.0
                self._next_goal(t_next)
        elif self._hold_left > 0:
            self._hold_left -= 1
            if self._hold_left == 0:
                self._next_goal(t_next)
        self._step += 1

    # -- public ------------------------------------------------------------------------
    def sample(self, t_s: float) -> ReferenceSample:
        """Reference at mission time t_s (the last fixed step at or before t_s)."""
        if t_s == t_s:                               # NaN clock: stay where we are
            n_target = math.floor((t_s - self.t0_s) / self.dt_s + 1e-9)
            while self._step < n_target:
                self._advance_one()
        return ReferenceSample(t_s=t_s, q0_m=self._pos + self._off, q0_vel_m_s=self._vel.copy(),
                               q0_acc_m_s2=self._acc.copy(), payload_ref_m=self._pos.copy())

    @property
    def payload_ref_m(self) -> np.ndarray:
        return self._pos.copy()

    def goal(self) -> Optional[object]:
        i = self.status.index
        return self.mission.goals[i] if 0 <= i < len(self.mission.goals) else None
