"""Flight recorder: decimated, batched samples of a flight (ground truth + what each robot's
flight stack reports), kept in numpy-friendly lists and turned into arrays at the end.

One `record` call per recording tick (`mission.report.rate_hz`, 10-20 Hz by default): arrays
are copied once per tick for all robots at once, never per robot.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class RobotTelemetry:
    """What the runner extracts from the agents at one tick, batched over robots.
    NaN where an agent does not (yet) report a value."""
    ref_m: np.ndarray            # (N, 3) robot position reference (setpoint the stack tracks)
    node_m: np.ndarray           # (N, 3) virtual node q_i
    payload_ref_m: np.ndarray    # (N, 3) each stack's payload reference from its q_0(t)
    mode: list[str]              # (N,) agent phase / mode name
    neighbours_seen: np.ndarray  # (N,) confirmed neighbour tracks in each stack's perception


@dataclass
class FlightData:
    """The recorded flight as arrays. T samples, N robots."""
    t_s: np.ndarray              # (T,)
    robot_pos_m: np.ndarray      # (T, N, 3)
    robot_vel_m_s: np.ndarray    # (T, N, 3)
    robot_tilt_deg: np.ndarray   # (T, N)
    ref_m: np.ndarray            # (T, N, 3)
    node_m: np.ndarray           # (T, N, 3)
    tension_n: np.ndarray        # (T, N)
    attached: np.ndarray         # (T, N) bool
    mode: list[list[str]]        # T x N
    payload_pos_m: np.ndarray    # (T, 3)
    payload_vel_m_s: np.ndarray  # (T, 3)
    payload_ref_m: np.ndarray    # (T, 3) consensus of the stacks' payload references (NaN: none active)
    wind_m_s: np.ndarray         # (T, 3) mean wind over the robots
    min_separation_m: np.ndarray  # (T,) closest robot pair (centre to centre)
    neighbours_seen: np.ndarray  # (T, N) confirmed neighbour tracks per stack
    thrust_saturated: np.ndarray  # (T, N) 1.0: a rotor commanded at full (thrust at its cap); NaN: not reported

    @property
    def n(self) -> int:
        return self.robot_pos_m.shape[1]

    @property
    def tracking_error_m(self) -> np.ndarray:
        """(T,) |payload - payload reference|, NaN where no reference was active."""
        return np.linalg.norm(self.payload_pos_m - self.payload_ref_m, axis=1)


def tilt_deg(quat_xyzw: np.ndarray) -> np.ndarray:
    """Angle between body z and world z for (N, 4) quaternions (x, y, z, w)."""
    x, y = quat_xyzw[:, 0], quat_xyzw[:, 1]
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)
    # np.clip(cos_tilt, -1, 1) to the bit (NaN kept), without np.clip's Python layers: it runs every tick
    return np.degrees(np.arccos(np.minimum(np.maximum(cos_tilt, -1.0), 1.0)))


def min_separation(pos_m: np.ndarray) -> float:
    if len(pos_m) < 2:
        return float("inf")
    if len(pos_m) > 32:
        d, _ = cKDTree(pos_m).query(pos_m, k=2)
        return float(d[:, 1].min())
    d = np.linalg.norm(pos_m[:, None] - pos_m[None], axis=-1)
    d[np.diag_indices_from(d)] = np.inf
    return float(d.min())


def consensus_reference(payload_ref_m: np.ndarray, attached: np.ndarray) -> np.ndarray:
    """The payload reference of the flight: median over the attached robots' stacks (they
    compute the same q_0(t) from the same mission and GNSS clock; the median ignores a stack
    that is late or lost). NaN when no attached stack has an active reference."""
    ok = attached & np.all(np.isfinite(payload_ref_m), axis=1)
    if not ok.any():
        return np.full(3, np.nan)
    return np.median(payload_ref_m[ok], axis=0)


class FlightRecorder:
    """Collects samples at `rate_hz` of simulated time."""

    def __init__(self, n: int, rate_hz: float = 20.0):
        self.n = n
        self.period_s = 1.0 / rate_hz
        self._next_t = 0.0
        self._cols: dict[str, list] = {k: [] for k in (
            "t_s", "robot_pos_m", "robot_vel_m_s", "robot_tilt_deg", "ref_m", "node_m", "tension_n",
            "attached", "mode", "payload_pos_m", "payload_vel_m_s", "payload_ref_m", "wind_m_s",
            "min_separation_m", "neighbours_seen", "thrust_saturated")}
        self.max_tilt_deg = 0.0   # updated at every call of `observe` (full rate), not only at ticks

    def due(self, t_s: float) -> bool:
        return t_s + 1e-9 >= self._next_t

    def __len__(self) -> int:
        return len(self._cols["t_s"])

    @property
    def last_t_s(self) -> float | None:
        """Time of the latest sample (None: nothing recorded yet)."""
        t = self._cols["t_s"]
        return t[-1] if t else None

    def record(self, state, tel: RobotTelemetry) -> dict:
        """Store one sample from a WorldState-like object; returns the sample (for live logging)."""
        return self.record_status(self.record_truth(state), tel)

    def record_truth(self, state) -> dict:
        """The first half of `record`: the sample's ground-truth columns (a runner takes them
        while the stacks still step, `record_status` completes the sample with their status)."""
        self._next_t = max(self._next_t + self.period_s, state.t_s + 0.5 * self.period_s)
        tilt = tilt_deg(np.asarray(state.robot_quat_xyzw))
        self.max_tilt_deg = max(self.max_tilt_deg, float(tilt.max(initial=0.0)))
        return {
            "t_s": float(state.t_s),
            "robot_pos_m": np.array(state.robot_pos_m, dtype=float),
            "robot_vel_m_s": np.array(state.robot_vel_m_s, dtype=float),
            "robot_tilt_deg": tilt,
            "tension_n": np.array(state.tension_n, dtype=float),
            "attached": np.asarray(state.attached, dtype=bool).copy(),
            "payload_pos_m": np.array(state.payload_pos_m, dtype=float),
            "payload_vel_m_s": np.array(state.payload_vel_m_s, dtype=float),
            "wind_m_s": np.asarray(state.wind_m_s, dtype=float).reshape(-1, 3).mean(axis=0),
            "min_separation_m": min_separation(np.asarray(state.robot_pos_m, dtype=float)),
            "thrust_saturated": (np.full(self.n, np.nan) if state.thrust_saturated is None
                                 else np.asarray(state.thrust_saturated, dtype=float).copy()),
        }

    def record_status(self, truth: dict, tel: RobotTelemetry) -> dict:
        """The second half of `record`: `record_truth`'s columns and the stacks' status stored as
        one sample (in `record`'s key order); returns it."""
        attached = truth["attached"]
        s = {
            "t_s": truth["t_s"],
            "robot_pos_m": truth["robot_pos_m"],
            "robot_vel_m_s": truth["robot_vel_m_s"],
            "robot_tilt_deg": truth["robot_tilt_deg"],
            "ref_m": np.array(tel.ref_m, dtype=float),
            "node_m": np.array(tel.node_m, dtype=float),
            "tension_n": truth["tension_n"],
            "attached": attached,
            "mode": list(tel.mode),
            "payload_pos_m": truth["payload_pos_m"],
            "payload_vel_m_s": truth["payload_vel_m_s"],
            "payload_ref_m": consensus_reference(np.asarray(tel.payload_ref_m, dtype=float), attached),
            "wind_m_s": truth["wind_m_s"],
            "min_separation_m": truth["min_separation_m"],
            "neighbours_seen": np.array(tel.neighbours_seen, dtype=float),
            "thrust_saturated": truth["thrust_saturated"],
        }
        for k, v in s.items():
            self._cols[k].append(v)
        return s

    def observe_tilt(self, quat_xyzw: np.ndarray) -> None:
        """Cheap full-rate update of the maximum tilt (called every flight-stack tick)."""
        self.max_tilt_deg = max(self.max_tilt_deg, float(np.maximum.reduce(tilt_deg(np.asarray(quat_xyzw)), initial=0.0)))

    def data(self) -> FlightData:
        c = self._cols
        n = self.n
        if not c["t_s"]:
            z3 = np.zeros((0, n, 3))
            return FlightData(np.zeros(0), z3, z3, np.zeros((0, n)), z3, z3, np.zeros((0, n)),
                              np.zeros((0, n), bool), [], np.zeros((0, 3)), np.zeros((0, 3)),
                              np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros((0, n)), np.zeros((0, n)))
        st = {k: (v if k == "mode" else np.asarray(v)) for k, v in c.items()}
        return FlightData(**st)
