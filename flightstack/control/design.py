"""The designed formation every robot derives from the mission alone (no communication).

Each robot computes it from its own view of the mission (`Mission.robot_view`: its own nominal
cable and capability, the others at the swarm's nominal, its own planned release/join only):
the vertical offset from the payload reference to the virtual-node layer (q_0 = payload
reference + `node_offset_m` e_z) and the uniform virtual-spring rest lengths l_ij(0), l_i0(0)
come out the same on every robot (they take every row at what all robots are told alike); its
own design cable geometry, node-to-robot rest length l_i(0), capability f_max,i and nominal
tension share are its own. See docs/CONTROL.md for the derivations.

Geometry is written at the cable ends: a robot's hook is `hook_below_robot_m` under its centre,
the payload hook is the payload's top centre (half its height above the payload centre, which
is the point perception reports and the point goals are given for).
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from mission.schema import JoinEvent, Mission, ReleaseEvent, Robot

MAX_DESIGN_INCLINATION = 0.8   # r / L cap: a design cable never leans more than ~53 deg


def payload_half_height_m(mission: Mission) -> float:
    pay = mission.payload
    return pay.radius_m if pay.shape == "sphere" else pay.size_m[2] / 2.0


def _mass_kg(mission: Mission, r: Robot) -> float:
    return mission.controller.vehicle_mass_kg + r.counterweight_kg


def _max_thrust_n(mission: Mission, r: Robot) -> float:
    return mission.controller.vehicle_max_thrust_n * r.thrust_scale


def _capability_n(mission: Mission, r: Robot) -> float:
    g = mission.world.gravity_m_s2
    return max(0.0, mission.controller.load_thrust_fraction * _max_thrust_n(mission, r) - _mass_kg(mission, r) * g)


def robot_mass_kg(mission: Mission, k: int) -> float:
    """m_i of the control law: this robot's own mass (airframe + counterweight), 1-based k."""
    return _mass_kg(mission, mission.robot(k))


def robot_max_thrust_n(mission: Mission, k: int) -> float:
    return _max_thrust_n(mission, mission.robot(k))


def capability_n(mission: Mission, k: int) -> float:
    """f_max,i: the cable force robot k can carry inside its load thrust budget (N, >= 0).
    Nominal airframe: 0.52 * 88 N - 2.6 kg * g = 20.2 N, i.e. the paper's ~2 kg per robot."""
    return _capability_n(mission, mission.robot(k))


def attach_schedule(mission: Mission, robots: list[Robot] | None = None):
    """Initial hooked state (N,) and the planned (t_s, index, attached) changes, in time order
    (`robots`: mission.robot(k) for k = 1..N, if the caller has them already)."""
    robots = robots if robots is not None else [mission.robot(k) for k in range(1, mission.robot_count + 1)]
    att = tuple(bool(r.attached) for r in robots)
    changes = []
    for ev in sorted(mission.events, key=lambda e: e.t_s):
        if isinstance(ev, ReleaseEvent):
            changes.append((ev.t_s, ev.robot - 1, False))
        elif isinstance(ev, JoinEvent):
            changes.append((ev.t_s, ev.robot - 1, True))
    return att, tuple(changes)


@dataclass(frozen=True)
class FormationDesign:
    n: int
    half_height_m: float
    hook_below_m: float
    node_offset_m: float            # q_0 z - payload reference z
    cable_length_m: np.ndarray      # (N,)
    radius_m: np.ndarray            # (N,) design horizontal hook-to-hook distance r_i
    azimuth_rad: np.ndarray         # (N,) design direction of robot i seen from the payload
    vertical_m: np.ndarray          # (N,) design vertical hook-to-hook extent v_i
    node_radius_m: np.ndarray       # (N,) design |q_i - q_0| horizontally
    l_i0_m: np.ndarray              # (N,) design node-to-robot-hook distance l_i(0)
    l_ij0_m: float                  # uniform node-node rest length
    l_i00_m: float                  # node-centre (j = 0) rest length: the mean node radius
    node_centre_rest_m: np.ndarray  # (N,) node i's centre rest length: disc layout its own node radius, else l_i00_m
    capability_n: np.ndarray        # (N,) f_max,i
    mass_kg: np.ndarray             # (N,) m_i
    payload_weight_n: float
    attached0: tuple                # (N,) hooked at start
    attach_changes: tuple           # ((t_s, index, attached), ...) from release/join events

    def robot_altitude_above_payload_m(self, i: int) -> float:
        """Design altitude of robot index i's centre above the payload centre."""
        return self.half_height_m + self.vertical_m[i] + self.hook_below_m

    def attached_at(self, t_s: float) -> np.ndarray:
        """(N,) bool: which robots the mission plans to be hooked to the payload at mission
        time t (start state, then release and join events). Unplanned failures are not here."""
        att = np.array(self.attached0, dtype=bool)
        for t, i, a in self.attach_changes:
            if t > t_s:
                break
            att[i] = a
        return att

    def nominal_tension_n(self, i: int, t_s: float) -> float:
        """Robot index i's planned cable tension at mission time t: the payload weight shared in
        proportion to capability among the robots the mission has attached (0 if not attached)."""
        att = self.attached_at(t_s)
        if not att[i]:
            return 0.0
        w = self.capability_n * att
        tot = float(np.sum(w))
        share = w[i] / tot if tot > 0 else 1.0 / max(1, int(att.sum()))
        return float(self.payload_weight_n * share * self.cable_length_m[i] / self.vertical_m[i])

    def nominal_tension_schedule(self, i: int) -> tuple:
        """(value before any event, ((t_s, value from t_s on), ...)) of nominal_tension_n(i, t):
        it changes only at the planned events, so a controller looks it up instead of
        recomputing it every step."""
        times = sorted({t for t, _, _ in self.attach_changes})
        return self.nominal_tension_n(i, -math.inf), tuple((t, self.nominal_tension_n(i, t)) for t in times)


MEMO_SIZE = 8        # results kept per memoised O(N^2) function (see _memo)
_MEMOS: dict[str, OrderedDict] = {}


def _memo(name: str, key: tuple, compute):
    """`compute()` (a float), remembered by the exact bits of its inputs (`key`). Every robot's
    plan and outer loop derive the swarm-wide numbers from the same rows, O(N^2) each: in one
    process (lockstep) N robots would compute the same value N times (500 robots: ~50 s)."""
    table = _MEMOS.setdefault(name, OrderedDict())
    value = table.get(key)
    if value is None:
        value = table[key] = compute()
        while len(table) > MEMO_SIZE:
            table.popitem(last=False)
    else:
        table.move_to_end(key)
    return value


def _bits(a: np.ndarray) -> tuple:
    a = np.ascontiguousarray(a, dtype=float)
    return a.shape, a.tobytes()


def nearest_spacing_m(radius_m: np.ndarray, azimuth_rad: np.ndarray) -> float:
    """Nearest-neighbour distance of robots at (radius, azimuth) around the payload (0 for one)."""
    def compute() -> float:
        n = len(radius_m)
        if n < 2:
            return 0.0
        xy = np.stack([radius_m * np.cos(azimuth_rad), radius_m * np.sin(azimuth_rad)], axis=1)
        dd = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(n) * 1e9
        return float(np.min(dd))
    return _memo("spacing", (_bits(radius_m), _bits(azimuth_rad)), compute)


def _uniform_rest_length(q: np.ndarray, q0: np.ndarray, k_ij: float, k_0: float, l_i00,
                         range_m: float, robots_xy: np.ndarray | None = None) -> float:
    """_solve_rest_length, memoised by its inputs' bits (_memo)."""
    key = (_bits(q), _bits(q0), float(k_ij), float(k_0), _bits(np.asarray(l_i00, dtype=float)), float(range_m),
           None if robots_xy is None else _bits(robots_xy))
    return _memo("rest_length", key, lambda: _solve_rest_length(q, q0, k_ij, k_0, l_i00, range_m, robots_xy))


def _solve_rest_length(q: np.ndarray, q0: np.ndarray, k_ij: float, k_0: float, l_i00,
                       range_m: float, robots_xy: np.ndarray | None = None) -> float:
    """Least-squares uniform rest length l0 so the designed node layout is (as nearly as one
    number allows) an equilibrium of the node springs: minimise sum_i |F_i(l0)|^2 where
    F_i = sum_j k_ij (1 - l0/d_ij)(q_i - q_j) + k_0 (1 - l_i00,i/d_i0)(q_i - q_0), j within range
    (l_i00 (N,): each node's centre rest length)."""
    d = q[:, None, :] - q[None, :, :]
    dist = np.linalg.norm(d, axis=2)
    # the edges are the ones the law will use: w_ij by the ROBOTS' horizontal distance (the
    # LiDAR's), not the nodes' (up to ~1.5x farther apart: limited_vision's 2.5 m range saw no
    # node edge at all, l0 came out 0 and the ring collapsed at rest - CONTROL.md)
    rd = dist if robots_xy is None else np.linalg.norm(robots_xy[:, None] - robots_xy[None], axis=2)
    w = (dist > 1e-6) & (rd <= range_m)
    if not np.any(w):
        return 0.0
    unit = np.where(w[..., None], d / np.maximum(dist, 1e-9)[..., None], 0.0)
    a = k_ij * np.sum(np.where(w[..., None], d, 0.0), axis=1)        # terms without l0
    b = -k_ij * np.sum(unit, axis=1)                                   # coefficient of l0
    dc = q - q0
    rc = np.linalg.norm(dc, axis=1)
    uc = np.where(rc[:, None] > 1e-6, dc / np.maximum(rc, 1e-9)[:, None], 0.0)
    a = a + k_0 * (dc - np.broadcast_to(np.asarray(l_i00, dtype=float), (len(q),))[:, None] * uc)
    bb = float(np.sum(b * b))
    if bb < 1e-12:
        return float(np.median(dist[w]))
    return max(0.0, float(-np.sum(a * b) / bb))


def formation_design(mission: Mission, k_ij: float, k_track: float) -> FormationDesign:
    """The designed formation of `mission` (a robot's view: see the module docstring)."""
    c = mission.controller
    n = mission.robot_count
    robots = mission.robots_all()                             # (merges the defaults once)
    hh = payload_half_height_m(mission)
    hb = c.hook_below_robot_m
    start = mission.robot_start_positions()
    rel = start[:, :2] - np.asarray(mission.payload.start_m[:2], dtype=float)
    length = np.array([rb.cable_length_m for rb in robots])
    r0 = np.linalg.norm(rel, axis=1)
    az = np.arctan2(rel[:, 1], rel[:, 0])

    def geometry(lengths):
        rr = np.minimum(r0, MAX_DESIGN_INCLINATION * lengths)
        return rr, np.sqrt(lengths ** 2 - rr ** 2)

    # The swarm-wide numbers (node layer, rest lengths) come from what every robot is told alike:
    # in robot k's view (Mission.robot_view) its own row is its own cable, the others' the
    # swarm's nominal, so those numbers take robot k's row at the nominal too and agree on every
    # robot; robot k's own slot, v_k and l_k(0) use its own cable.
    own = mission.view_robot
    shared = length.copy()
    if own is not None:
        shared[own - 1] = mission.robots.defaults.cable_length_m
    r, v = geometry(length)
    r_s, v_s = (r, v) if np.array_equal(shared, length) else geometry(shared)
    # node layer: node_height_m above the highest robot hook (all robots lie below it: k_d < 1)
    top_hook = float(np.max(hh + v_s))               # highest design robot hook above payload centre
    node_offset = top_hook + c.node_height_m         # h_c - payload centre
    rise = node_offset - hh                           # h_c - payload hook
    node_r = r * rise / v
    l_i0 = (rise - v) * length / v
    node_r_s = r_s * rise / v_s
    q = np.stack([node_r_s * np.cos(az), node_r_s * np.sin(az)], axis=1)
    rng = [rb.perception_range_m or mission.sensors.lidar_range_m for rb in robots]
    l_i00 = float(np.mean(node_r_s))
    # node-centre rest lengths: a ring (the paper's formation; also one whose starts are spread to
    # fit uncertain cables) rests every node at the one mean radius; a disc rests each node at its
    # own design radius (the mean drove swarm_500's disc onto one ring: inner robots flew out,
    # outer ones in, 100 robots met on a 10 m ring and collided; docs/PERFORMANCE.md)
    centre = node_r_s.copy() if mission.robots.layout == "disc" else np.full(n, l_i00)
    robots_xy = np.stack([r_s * np.cos(az), r_s * np.sin(az)], axis=1)
    l_ij0 = _uniform_rest_length(q, np.zeros(2), k_ij, k_track, centre, float(np.min(rng)), robots_xy)
    cap = np.array([_capability_n(mission, rb) for rb in robots])
    mass = np.array([_mass_kg(mission, rb) for rb in robots])
    att0, changes = attach_schedule(mission, robots)
    return FormationDesign(n=n, half_height_m=hh, hook_below_m=hb, node_offset_m=node_offset,
                           cable_length_m=length, radius_m=r, azimuth_rad=az, vertical_m=v,
                           node_radius_m=node_r, l_i0_m=l_i0, l_ij0_m=l_ij0, l_i00_m=l_i00, node_centre_rest_m=centre,
                           capability_n=cap, mass_kg=mass,
                           payload_weight_n=mission.payload.mass_kg * mission.world.gravity_m_s2,
                           attached0=att0, attach_changes=changes)


def mapped_rest_design(mission: Mission, k_ij: float, k_0: float, range_m: float, fade: bool = False):
    """`node_rest_map` (the `mapped_rest_lengths` addition): (rest_m, cable_m, rise_m, centre (N,)).

    The node springs of a disc rest on one hook spacing rest_m (the least-squares uniform rest
    length of the designed *hook* layout, its centre edges at each hook's own design radius), mapped
    at each edge through the design cable lines at the nominal cable cable_m onto the node layer
    rise_m above the payload hook (kernels.mapped_rest_lengths); centre[i] is node i's centre rest
    length: its design node radius plus the radial residual (over k_0) of those springs at the
    designed layout, so that the designed layout is an equilibrium radially. Every robot computes
    the same numbers: all rows at the nominal cable (what every robot is told alike). `fade`
    (node_edge_fade): the edges weighted as kernels.edge_fade weights them."""
    c = mission.controller
    cable = float(mission.robots.defaults.cable_length_m)
    hh = payload_half_height_m(mission)
    start = mission.robot_start_positions()
    rel = start[:, :2] - np.asarray(mission.payload.start_m[:2], dtype=float)
    r0 = np.linalg.norm(rel, axis=1)
    az = np.arctan2(rel[:, 1], rel[:, 0])
    r = np.minimum(r0, MAX_DESIGN_INCLINATION * cable)
    v = np.sqrt(cable ** 2 - r ** 2)
    rise = float(np.max(hh + v)) + c.node_height_m - hh

    def compute():
        xy = np.stack([r * np.cos(az), r * np.sin(az)], axis=1)
        node_r = r * rise / v
        q = np.stack([node_r * np.cos(az), node_r * np.sin(az)], axis=1)
        rest = _solve_rest_length(xy, np.zeros(2), k_ij, k_0, r.copy(), range_m, xy)
        n = len(r)
        centre = node_r.copy()
        if n < 2 or rest <= 0:
            return rest, centre
        rd = np.linalg.norm(xy[:, None] - xy[None], axis=2)
        w = (rd > 1e-6) & (rd <= range_m)
        ii, jj = np.nonzero(w)
        e = xy[ii] - xy[jj]
        e = 0.5 * rest * e / np.linalg.norm(e, axis=1)[:, None]
        mid = 0.5 * (xy[ii] + xy[jj])

        from flightstack.control.kernels import _map_scale   # the law's own map (kernels imports this module)

        def node(p):
            return p * np.array([_map_scale(x, y, cable, rise) for x, y in p.tolist()])[:, None]
        l0 = np.linalg.norm(node(mid + e) - node(mid - e), axis=1)
        d = q[ii] - q[jj]
        dist = np.linalg.norm(d, axis=1)
        wt = np.ones(len(ii))
        if fade:
            h = rd[ii, jj]
            wt = np.where(h <= rest, 1.0, np.clip((range_m - h) / max(range_m - rest, 1e-3), 0.0, 1.0))
        f = -k_ij * (wt * (1.0 - l0 / np.maximum(dist, 1e-9)))[:, None] * d
        force = np.zeros((n, 2))
        np.add.at(force, ii, f)
        u = np.where(node_r[:, None] > 1e-6, q / np.maximum(node_r, 1e-9)[:, None], 0.0)
        centre = np.maximum(node_r - np.sum(force * u, axis=1) / k_0, 0.0)
        return rest, centre
    key = (_bits(r), _bits(az), cable, rise, float(k_ij), float(k_0), float(range_m), bool(fade))
    rest, centre = _memo("mapped_rest", key, compute)
    return float(rest), cable, rise, centre
