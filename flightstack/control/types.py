"""Inputs and outputs of an outer-loop controller (dissipative or baseline). ENU, SI units.

Every outer loop implements `OuterLoop.compute(obs, ref) -> ControlOutput` and `reset()`; the agent builds
`Observation` from its own link telemetry and perception only (never ground truth).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


def all_finite(v) -> bool:
    """np.all(np.isfinite(v)) for the stack's small vectors, in Python floats: the same answer
    without numpy's two calls (~3-10 us on 3 elements, each tick per robot in several places)."""
    return all(map(math.isfinite, np.asarray(v, dtype=float).ravel().tolist()))


@dataclass
class Neighbour:
    """A tracked neighbour robot (from LiDAR clusters + Kalman filter), absolute ENU."""
    track_id: int
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    age_s: float = 0.0


class Neighbours(list):
    """The neighbour tracker's output: a list of Neighbour whose tracks are also stacked as the
    controllers read them, `track_ids` (k,) int64, `positions_m` and `velocities_m_s` (k, 3)
    C-contiguous (each Neighbour's arrays are row views of these). Read-only by convention;
    `copy()` keeps the stacked arrays (`neighbour_arrays`)."""
    __slots__ = ("track_ids", "positions_m", "velocities_m_s")

    def copy(self) -> "Neighbours":
        out = Neighbours(self)
        out.track_ids, out.positions_m, out.velocities_m_s = self.track_ids, self.positions_m, self.velocities_m_s
        return out


_NO_IDS = np.zeros(0, dtype=np.int64)
_NO_POINTS = np.zeros((0, 3))


def neighbour_arrays(neighbours) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(track ids (k,) int64, positions (k, 3), velocities (k, 3)) of a list of Neighbour: the
    tracker's own stacked arrays for its `Neighbours`, else stacked here (the same values)."""
    if type(neighbours) is Neighbours and len(neighbours.track_ids) == len(neighbours):
        return neighbours.track_ids, neighbours.positions_m, neighbours.velocities_m_s
    if not neighbours:
        return _NO_IDS, _NO_POINTS, _NO_POINTS
    return (np.array([n.track_id for n in neighbours], dtype=np.int64),
            np.array([n.position_m for n in neighbours], dtype=float).reshape(-1, 3),
            np.array([n.velocity_m_s for n in neighbours], dtype=float).reshape(-1, 3))


def copy_neighbours(neighbours) -> list:
    """A new list of the same neighbours (a `Neighbours` stays one, with its stacked arrays)."""
    return neighbours.copy() if type(neighbours) is Neighbours else list(neighbours)


@dataclass
class Observation:
    t_s: float
    position_m: np.ndarray                  # own position (autopilot's GNSS/RTK estimate), ENU
    velocity_m_s: np.ndarray
    neighbours: list[Neighbour] = field(default_factory=list)
    payload_position_m: np.ndarray | None = None   # filtered payload estimate, ENU absolute
    payload_velocity_m_s: np.ndarray | None = None
    cable_force_n: np.ndarray | None = None        # force the cable exerts on this robot (ENU, points to payload)
    attached: bool = True


@dataclass
class ReferenceSample:
    """Formation-centre reference q_0(t) from ruckig (the virtual-node layer), and the payload's."""
    t_s: float
    q0_m: np.ndarray
    q0_vel_m_s: np.ndarray
    q0_acc_m_s2: np.ndarray                 # a_expected
    payload_ref_m: np.ndarray


@dataclass
class ControlOutput:
    acceleration_m_s2: np.ndarray           # setpoint for the autopilot (ENU, PX4 semantics: gravity excluded)
    virtual_node_m: np.ndarray | None = None
    terms: Mapping[str, Any] = field(default_factory=dict)   # named contributions (telemetry/debugging):
    # the dissipative loop's are kernels.OutputTerms (its OUTPUT record's fields), the baselines' a dict


class OuterLoop(Protocol):
    def compute(self, obs: Observation, ref: ReferenceSample) -> ControlOutput: ...

    def reset(self) -> None:
        """Forget filter and integral state (the agent calls it when the loop takes over)."""

    def set_cable_lift(self, lift_m: float) -> None:
        """Fly the own slot lift_m higher (negative: lower) than the nominal cable puts it, from
        the next step on and across reset() (controller.takeoff.own_cable_slot)."""

    def hold_begins(self) -> None:
        """The own state has gone stale (controller.offboard_reentry_warm): keep the slow integrals
        as they are now for the next `resume`."""

    def hold_cancel(self) -> None:
        """The own state is back before the autopilot can have left OFFBOARD: forget hold_begins."""

    def resume(self, obs: Observation, ref: ReferenceSample, first: bool) -> None:
        """Take the robot back after an autopilot hold (controller.offboard_reentry_warm): called
        before each step until OFFBOARD is accepted (`first`: the first of them); the slow
        integrals as they were at hold_begins (else at the first), the rest from the robot's present state."""

    def warm_start(self, obs: Observation, ref: ReferenceSample, wind_accel_m_s2) -> float:
        """Take over a flying robot with a loaded cable (SlotTakeoff's hand-over): reset, then
        start the state from the robot's present state; wind_accel_m_s2 (2,): the horizontal
        wind feed-forward the take-off held. Returns the cable lift (m, as set_cable_lift) the
        loop now flies: 0.0 unless it started the slot where the robot is."""
