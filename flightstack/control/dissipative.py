"""The paper's dissipative outer loop for one robot (eq. control, h_1,i, h_2,i, a_cmd).

    q_i   = x_i + (h_c - h_i)/(h_i - h_{n+1}) (x_i - x_{n+1})           virtual node
    k_d,i = (h_{n+1} - h_i)/(h_{n+1} - h_c)
    h_1,i = -k_d k_ij  sum_j w_ij (1 - l_ij(0)/l_ij)(q_i - q_j)_hor     node springs (j = 0: q_0)
            -k_d c_ij  sum_j w_ij/l_ij^2 ((q_i - q_j).(dq_i - dq_j))(q_i - q_j)_hor
            +k_i (1 - l_i(0)/l_i)(q_i - x_i) + c_i/l_i^2 ((q_i - x_i).(dq_i - dx_i))(q_i - x_i)
    h_2,i = -k_d f_c (dq_i - dq_0)_hor                                    friction to the centre
    a_sp  = a_expected + (h_1,i + h_2,i - f_ff,i)/m_i                    (PX4 semantics)

Gravity is handled once: the paper's u_i contains -m_i g and a_cmd adds +g back, so the two
cancel; PX4's acceleration setpoint excludes gravity (the autopilot adds its hover thrust), so
nothing gravity-related is added here. The paper's -f_i (cable force on the robot, compensated
by thrust) and +f_i/m_i in a_cmd cancel too; what the autopilot needs on top of the kinematic
a_cmd is the compensation of the cable's pull, which PX4 does not know about:
f_ff = tension_ff * LPF(f_hat) (f_hat: perceived cable force on this robot, low-passed to its
quasi-static part, magnitude capped at the robot's capability f_max,i). With the pull compensated the robot would be rigid in altitude,
so the node-to-robot rest length l_i(0) carries a tension admittance: l_i(0) = design +
(T_filtered - T_nominal)/k_yield * L/v (a robot pulled harder than its planned share sinks
and hands load to the others, one pulled less climbs - only while the payload should hang;
T_nominal is capability-weighted, so a weak robot yields first).
x_i is the robot's cable hook and x_{n+1} the payload hook (the paper's attachment points).
All choices are discussed in docs/CONTROL.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.control import kernels as K
from flightstack.control.design import FormationDesign
from flightstack.control.types import ControlOutput, Observation, ReferenceSample
from mission.schema import ControllerGains, Mission

MIN_DROP_M = 0.3          # h_i - h_{n+1} floor: the q_i formula's denominator
MAX_YIELD_M = 1.0         # largest altitude the tension admittance may give away
YIELD_Z_TAU_S = 4.0       # payload-altitude anchor of that integral's common mode
YIELD_FADE_S = 2.0        # that integral fades out while it is not running
YIELD_TAU_S = 3.0         # integral of the vertical tension-share error in the admittance (0: off)
CLIMB_SHARE = 1.0         # how far (share of MAX_YIELD_M) an under-loaded robot may climb (see CONTROL.md)
TENSION_TAU_S = 0.4       # low-pass of the tension the admittance uses
USE_PAYLOAD_VELOCITY = False   # see CONTROL.md: the tracker's payload velocity is too noisy to differentiate q_i with
HOLD_TAU_S = 4.0
NODE_PAYLOAD_Z_FROM_REFERENCE = True   # q_i, k_d from the reference payload altitude (CONTROL.md)
CENTRE_TAU_S = 8.0        # payload-anchored centre integral (0: off)
CENTRE_MAX_M = 3.0
HANG_BLEND_M = 0.3        # payload reference height over its support for full hanging behaviour          # vertical integral on the node-robot spring (see module doc)
NB_MERGE_M = 0.6          # a track this close to a held neighbour is that neighbour
HOR_HOLD_SHARE = 0.5      # horizontal integral capped at this share of f_max,i
THRUST_MAX_FRACTION = 0.9  # MPC_THR_MAX-like ceiling on total thrust
THRUST_MIN_FRACTION = 0.25  # keep some thrust (never command free fall)

DEFAULT_GAINS = dict(k_ij=10.0, c_ij=6.0, k_i=20.0, c_i=10.0, f_c=4.0, k_track=10.0, c_track=6.0,
                     k_yield=15.0, tension_ff=1.0, tension_ff_z=0.0, tau_hor_s=0.0, neighbour_hold_s=2.0,
                     k_sep=0.0, sep_fraction=0.85)
GAIN_KEYS = ("k_ij", "c_ij", "k_i", "c_i", "f_c", "k_track", "c_track", "k_yield", "tension_ff", "tension_ff_z",
             "tau_hor_s", "k_sep", "sep_fraction")          # kernels.G_* order
_NO_POINTS = np.zeros((0, 3))
_NO_PAYLOAD = np.zeros(0)
_ZERO3 = np.zeros(3)


def resolve_gains(mission: Mission, robot: int) -> dict:
    """Defaults < mission.controller.gains < robots.list[k].controller (per-robot override)."""
    g = dict(DEFAULT_GAINS)
    for src in (mission.controller.gains, mission.robot(robot).controller):
        for k, v in src.model_dump().items():
            if v is not None and k in g:
                g[k] = float(v)
    return g


@dataclass
class NodeState:
    q_m: np.ndarray        # (..., 3) virtual nodes
    dq_m_s: np.ndarray     # (..., 3) their velocities
    k_d: np.ndarray        # (...,)


def virtual_nodes(p_m, v_m_s, pay_m, pay_v_m_s, h_c_m: float, dh_c_m_s: float) -> NodeState:
    """q_i (the cable line extended to the node layer h_c) and dq_i/dt for hook points p (..., 3)
    given the payload hook. Vectorised over leading axes."""
    p = np.asarray(p_m, dtype=float)
    v = np.asarray(v_m_s, dtype=float)
    rel = p - pay_m
    drel = v - pay_v_m_s
    dz = np.maximum(rel[..., 2], MIN_DROP_M)
    ddz = np.where(rel[..., 2] > MIN_DROP_M, drel[..., 2], 0.0)
    up = h_c_m - p[..., 2]
    s = up / dz
    ds = ((dh_c_m_s - v[..., 2]) * dz - up * ddz) / (dz * dz)
    q = p + s[..., None] * rel
    dq = v + ds[..., None] * rel + s[..., None] * drel
    k_d = np.minimum(np.maximum(dz / max(float(h_c_m - pay_m[2]), MIN_DROP_M), 0.02), 1.0)
    return NodeState(q, dq, k_d)


def node_spring_terms(q_i, dq_i, q_j, dq_j, w_j, k, c, l0):
    """Horizontal virtual spring and damper forces on node i from nodes j (M, 3), per unit
    k_d: (-sum k w (1 - l0/l) d, -sum c w/l^2 (d.dd) d) with d = (q_i - q_j)_hor; k, c, l0
    scalars or (M,) per edge."""
    d = (q_i - q_j)[..., :2]
    dd = (dq_i - dq_j)[..., :2]
    l2 = np.einsum("ij,ij->i", d, d)
    ok = (w_j > 0) & (l2 > 1e-6)
    lsafe = np.sqrt(np.where(ok, l2, 1.0))
    wk = np.where(ok, w_j, 0.0)
    a = k * wk * (1.0 - l0 / lsafe)
    b = c * wk * np.einsum("ij,ij->i", d, dd) / (lsafe * lsafe)
    out_s = np.zeros(3)
    out_d = np.zeros(3)
    out_s[:2] = -(a @ d)
    out_d[:2] = -(b @ d)
    return out_s, out_d


def saturate(a_sp: np.ndarray, mass_kg: float, max_thrust_n: float, tilt_max_rad: float, g: float):
    """Clip an acceleration setpoint (gravity excluded) to what the robot can fly: vertical
    first (thrust floor/ceiling), then horizontal within the tilt limit and the remaining thrust."""
    s = a_sp + np.array([0.0, 0.0, g])
    s_max = THRUST_MAX_FRACTION * max_thrust_n / mass_kg
    sz = min(max(float(s[2]), THRUST_MIN_FRACTION * g), s_max)
    h = math.hypot(s[0], s[1])
    h_max = min(sz * math.tan(tilt_max_rad), math.sqrt(max(s_max * s_max - sz * sz, 0.0)))
    sat = (sz != s[2]) or h > h_max
    if h > h_max:
        s[:2] *= h_max / h
    s[2] = sz
    return s - np.array([0.0, 0.0, g]), sat


class DissipativeController:
    """OuterLoop for robot `robot` (1-based). Stateful only in the tension low-pass."""

    def __init__(self, mission: Mission, robot: int, design: FormationDesign | None = None):
        from flightstack.control import design_for   # cached per mission
        self.mission = mission
        self.robot = robot
        self.i = robot - 1
        self.gains = resolve_gains(mission, robot)
        self.design = design if design is not None else design_for(mission, self.gains)
        d = self.design
        c = mission.controller
        self.mass_kg = float(d.mass_kg[self.i])
        self.max_thrust_n = c.vehicle_max_thrust_n * mission.robot(robot).thrust_scale
        self.f_max_n = float(d.capability_n[self.i])
        self.tilt_max_rad = math.radians(c.tilt_max_deg)
        self.g = mission.world.gravity_m_s2
        self.range_m = mission.robot(robot).perception_range_m or mission.sensors.lidar_range_m
        self.hh = d.half_height_m
        self.hb = d.hook_below_m
        self.l_i0_design = float(d.l_i0_m[self.i])
        self.yield_ratio = float(d.cable_length_m[self.i] / d.vertical_m[self.i])
        self._member_r2 = float(np.max(d.cable_length_m)) ** 2
        xy = np.stack([d.radius_m * np.cos(d.azimuth_rad), d.radius_m * np.sin(d.azimuth_rad)], axis=1)
        dd = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(d.n) * 1e9
        self._design_spacing_m = float(np.min(dd)) if d.n > 1 else 0.0
        # filter and integral state (kernels.S_*): tension low-pass, vertical and horizontal hold
        # integrals, admittance integral, centre integral, last step saturated
        self._state = np.zeros(K.N_STATE)
        self._nb_mem = {}                # track id -> (positions relative to the payload, row, t last seen)
        self._start_rest_z = max(mission.payload.start_m[2], self.hh)
        self._platforms = [(pl.center_xy_m[0], pl.center_xy_m[1], pl.size_m[0] / 2, pl.size_m[1] / 2, pl.top_z_m)
                           for pl in mission.world.platforms]
        self._t_nom = self.design.nominal_tension_schedule(self.i)
        self._gains_key = self._gains_vec = None
        self._const_key = self._const = None    # kernel constants: see _const_vec
        self._dt = 0.0
        K.warm_up()
        self.rest_slack_m = float(c.takeoff_slack_m)   # the agent's takeoff slack (see compute)

    def _const_vec(self) -> np.ndarray:
        """The kernel's constants, rebuilt when an attribute they come from changes (those are
        public and compute_numpy reads them live, so the compiled law must too; the module's
        tunables are read when the vector is built)."""
        key = (self.hb, self.range_m, self.f_max_n, self.l_i0_design, self.yield_ratio, self.mass_kg,
               self.max_thrust_n, self.tilt_max_rad, self.g, id(self.design))
        if key != self._const_key:
            d = self.design
            self._const_key, self._const = key, np.array(
                [self.hb, self.range_m ** 2, self._member_r2, self._design_spacing_m, d.l_ij0_m, d.l_i00_m,
                 self.f_max_n, self.l_i0_design, self.yield_ratio, self.yield_ratio ** -1, self.mass_kg,
                 self.max_thrust_n, math.tan(self.tilt_max_rad), self.g, MIN_DROP_M, TENSION_TAU_S, YIELD_Z_TAU_S,
                 YIELD_FADE_S, YIELD_TAU_S, MAX_YIELD_M, CLIMB_SHARE, HOLD_TAU_S, CENTRE_TAU_S, CENTRE_MAX_M,
                 HOR_HOLD_SHARE, THRUST_MAX_FRACTION, THRUST_MIN_FRACTION], dtype=float)
        return self._const

    def hanging_factor(self, payload_ref_m) -> float:
        """0 when the reference payload rests on the ground or a platform, rising to 1 at
        HANG_BLEND_M above it."""
        x, y, z = np.asarray(payload_ref_m, dtype=float).tolist()
        top = 0.0
        for cx, cy, hx, hy, top_z in self._platforms:
            if abs(x - cx) <= hx and abs(y - cy) <= hy:
                top = max(top, top_z)
        rest = max(top + self.hh, self._start_rest_z if top == 0.0 else top + self.hh)
        return min(max((z - rest) / HANG_BLEND_M, 0.0), 1.0)     # np.clip's value (NaN stays NaN)

    def reset(self) -> None:
        """Forget the filter and integral state (call when the law takes over the robot)."""
        self._state[:] = 0.0
        self._nb_mem = {}

    # the state vector's fields (compute_numpy and the tests read and write these)
    _t_last = K.state_field(K.S_HAS_T, 1, optional=True)
    _t_filt = K.state_field(K.S_HAS_FILT, 3, optional=True)
    _hold_n = K.state_field(K.S_HOLD_N)
    _hold_hor_n = K.state_field(K.S_HOLD_HOR, 2)
    _yield_i_m = K.state_field(K.S_YIELD_I)
    _centre_i = K.state_field(K.S_CENTRE, 2)
    _sat = K.state_field(K.S_SAT, kind=bool)

    def _force_filtered(self, t_s: float, force_n: np.ndarray) -> np.ndarray:
        """First-order low-pass (TENSION_TAU_S) of the perceived cable force: the quasi-static
        pull. Feeding the raw force forward would close a fast loop around the stiff cable
        (bounce at ~100 rad/s behind ~0.1 s of filter + autopilot lag), which drove slack/taut
        oscillations in full physics."""
        if self._t_filt is None or self._t_last is None or not (t_s > self._t_last):
            if self._t_filt is None:
                self._t_filt = force_n.copy()
        else:
            a = min(1.0, (t_s - self._t_last) / TENSION_TAU_S)
            self._t_filt = self._t_filt + a * (force_n - self._t_filt)
        self._t_last = t_s
        return self._t_filt

    def _neighbour_points(self, obs: Observation, pay: np.ndarray, pay_v: np.ndarray):
        """Positions, velocities and weights (M,) of the neighbours the node springs use: the
        tracked ones (weight 1) and, for `neighbour_hold_s`, those whose track was just lost,
        held at their last position relative to the perceived payload with a weight fading to
        0. The LiDAR's vertical FOV (-7 deg) loses a neighbour 0.17 m lower at 1.4 m, or
        behind a 10 deg wind tilt; with the uniform (pre-stressed) rest length every such flicker
        was a 3-5 N kick sideways (CONTROL.md, "Faults"). A held neighbour is dropped once a
        track is within NB_MERGE_M of it (the tracker re-acquired it under a new id)."""
        hold_s = self.gains["neighbour_hold_s"]
        t = obs.t_s
        nb = obs.neighbours
        if nb:
            cur_p = np.array([n.position_m for n in nb], dtype=float).reshape(-1, 3)
            cur_v = np.array([n.velocity_m_s for n in nb], dtype=float).reshape(-1, 3)
        else:
            cur_p = cur_v = _NO_POINTS
        if hold_s <= 0:
            return cur_p, cur_v, np.ones(len(nb))
        mem = self._nb_mem
        rel_now = cur_p - pay
        for k, n in enumerate(nb):
            mem[n.track_id] = (rel_now, k, t)
        held = [(tid, v) for tid, v in mem.items() if v[0] is not rel_now]    # remembered, not tracked now
        if not held:
            return cur_p, cur_v, np.ones(len(nb))
        rel_h = np.array([r[k] for _, (r, k, _) in held]).reshape(-1, 3)
        age_h = np.array([t - t_seen for _, (_, _, t_seen) in held], dtype=float)
        pts, vel, w, keep = K.hold_neighbours(cur_p, cur_v, pay, pay_v, rel_h, age_h, float(hold_s), NB_MERGE_M ** 2)
        for (tid, _), kept in zip(held, keep.tolist()):
            if not kept:
                del mem[tid]
        return pts, vel, w

    def compute(self, obs: Observation, ref: ReferenceSample) -> ControlOutput:
        """The law (compiled: kernels.dissipative_step; compute_numpy is the same law in numpy,
        operation for operation). Here: the payload point the nodes use and the neighbours."""
        if USE_PAYLOAD_VELOCITY or not NODE_PAYLOAD_Z_FROM_REFERENCE:
            return self.compute_numpy(obs, ref)
        gk = self.gains
        key = tuple([gk[k] for k in GAIN_KEYS])
        if key != self._gains_key:
            self._gains_key, self._gains_vec = key, np.array(key, dtype=float)
        pay_ref_m = np.asarray(ref.payload_ref_m, dtype=float)
        q0v = np.asarray(ref.q0_vel_m_s, dtype=float)
        beta = self.hanging_factor(pay_ref_m)
        r0, r1, r2 = pay_ref_m.tolist()
        v0, v1, v2 = q0v.tolist()
        slack = self.rest_slack_m
        drop = slack * (1.0 - beta)
        ddrop = -slack * v2 / HANG_BLEND_M if 0.0 < beta < 1.0 else 0.0
        pr0, pr1, pr2 = r0 + 0.0, r1 + 0.0, r2 + self.hh - drop
        pay_obs = obs.payload_position_m
        if pay_obs is not None:
            pay_obs = np.asarray(pay_obs, dtype=float)
        if pay_obs is not None and beta > 0.0:
            o0, o1, _ = pay_obs.tolist()
            pay = np.array((beta * (o0 + 0.0) + (1 - beta) * pr0, beta * (o1 + 0.0) + (1 - beta) * pr1, pr2))
        else:
            pay = np.array((pr0, pr1, pr2))
        pay_v = np.array((v0 - 0.0, v1 - 0.0, v2 - ddrop))
        nb_p, nb_v, nb_w = self._neighbour_points(obs, pay, pay_v)
        attached = bool(obs.attached)
        f = obs.cable_force_n
        f_hat = _ZERO3 if (f is None or not attached) else np.asarray(f, dtype=float)
        t_s = float(obs.t_s)
        t_nom = self.nominal_tension_n(t_s) if attached else 0.0
        out = K.dissipative_step(np.asarray(obs.position_m, dtype=float), np.asarray(obs.velocity_m_s, dtype=float),
                                 nb_p, nb_v, nb_w, pay, pay_v, np.asarray(ref.q0_m, dtype=float), q0v,
                                 np.asarray(ref.q0_acc_m_s2, dtype=float), pay_ref_m,
                                 _NO_PAYLOAD if pay_obs is None else pay_obs, f_hat, t_s, beta, drop, ddrop,
                                 t_nom, attached, self._gains_vec, self._const_vec(), self._state)
        k_d, m_eff, l_i, l_i0, yield_m, yield_i, t_mag, used, sat = out[K.O_SCALARS:].tolist()
        sat = bool(sat)
        terms = dict(spring_nodes=out[0:3], damping_nodes=out[3:6], friction=out[6:9], separation=out[9:12],
                     spring_robot=out[12:15], damping_robot=out[15:18], tension_ff=out[18:21], hold=out[21:24],
                     k_d=k_d, beta=beta, m_eff=m_eff, centre_shift_m=out[K.O_CENTRE:K.O_CENTRE + 2], l_i=l_i,
                     l_i0=l_i0, yield_m=yield_m, yield_i_m=yield_i, tension_n=t_mag, tension_nominal_n=t_nom,
                     neighbours_used=int(used), saturated=sat, a_unsaturated=out[K.O_A_RAW:K.O_A_RAW + 3])
        self.last_terms = terms
        return ControlOutput(acceleration_m_s2=out[K.O_A_SP:K.O_A_SP + 3], virtual_node_m=out[K.O_Q_I:K.O_Q_I + 3],
                             terms=terms)

    def nominal_tension_n(self, t_s: float) -> float:
        """design.nominal_tension_n(i, t_s) from its schedule (it changes only at planned events)."""
        value = self._t_nom[0]
        for t_k, v_k in self._t_nom[1]:
            if t_k > t_s:
                break
            value = v_k
        return value

    def compute_numpy(self, obs: Observation, ref: ReferenceSample) -> ControlOutput:
        """The law in numpy (the reference of the compiled compute)."""
        gk = self.gains
        hook = np.array([0.0, 0.0, self.hb])
        p_i = np.asarray(obs.position_m, dtype=float) - hook
        v_i = np.asarray(obs.velocity_m_s, dtype=float)
        # beta: 0 while the reference has the payload resting on a support (before lift-off,
        # after lowering), 1 once it should hang: a resting payload is not a pendulum, and
        # building q_i through it lets a taut robot drag it along the ground (see CONTROL.md)
        pay_ref = np.asarray(ref.payload_ref_m, dtype=float) + [0.0, 0.0, self.hh]
        beta = self.hanging_factor(ref.payload_ref_m)
        # resting payload: the design layout is flown slack_m lower (the agent's takeoff slack),
        # so the robots' takeoff pose is already an equilibrium of the node springs; the offset
        # fades out with beta while the reference lifts the payload off
        drop = self.rest_slack_m * (1.0 - beta)
        ddrop = -self.rest_slack_m * float(ref.q0_vel_m_s[2]) / HANG_BLEND_M if 0.0 < beta < 1.0 else 0.0
        pay_ref[2] -= drop
        self._dt = 0.0 if self._t_last is None else max(0.0, min(0.1, obs.t_s - self._t_last))
        pay_v = np.asarray(ref.q0_vel_m_s, dtype=float) - [0.0, 0.0, ddrop]
        if obs.payload_position_m is not None and beta > 0.0:
            pay = beta * (np.asarray(obs.payload_position_m, dtype=float) + [0.0, 0.0, self.hh]) + (1 - beta) * pay_ref
            if USE_PAYLOAD_VELOCITY and obs.payload_velocity_m_s is not None:
                pay_v = np.asarray(obs.payload_velocity_m_s, dtype=float)
        else:   # not perceived (or resting): it is where the reference puts it
            pay = pay_ref
        if NODE_PAYLOAD_Z_FROM_REFERENCE and not (USE_PAYLOAD_VELOCITY and obs.payload_velocity_m_s is not None):
            pay_v = np.array([pay_v[0], pay_v[1], float(ref.q0_vel_m_s[2]) - ddrop])
        if NODE_PAYLOAD_Z_FROM_REFERENCE:
            # the nodes use the perceived payload's horizontal position but the reference
            # altitude (see CONTROL.md, "Virtual nodes at the reference altitude"): otherwise a
            # payload lagging below its reference contracts every node, the node springs push the
            # whole ring outwards, and at this cable inclination that catapults the payload
            pay = np.array([pay[0], pay[1], pay_ref[2]])
        h_c = float(ref.q0_m[2]) - drop
        dh_c = float(ref.q0_vel_m_s[2]) - ddrop
        q0 = np.asarray(ref.q0_m, dtype=float) - [0.0, 0.0, drop]
        dq0 = np.asarray(ref.q0_vel_m_s, dtype=float) - [0.0, 0.0, ddrop]
        # this robot (row 0) and its perceived neighbours j = 1..n in one vectorised pass
        nb_p, nb_v, nb_w = self._neighbour_points(obs, pay, pay_v)
        m = len(nb_w)
        pts = np.empty((m + 1, 3))
        vel = np.empty((m + 1, 3))
        pts[0], vel[0] = p_i, v_i
        pts[1:], vel[1:] = nb_p, nb_v
        pts[1:, 2] -= self.hb
        nodes = virtual_nodes(pts, vel, pay, pay_v, h_c, dh_c)
        q_i, dq_i = nodes.q_m[0], nodes.dq_m_s[0]
        k_d = float(nodes.k_d[0])
        # edges: the neighbours' nodes (w_ij = 1 within perception range) and the formation
        # centre q_0 (j = 0, always known: the shared reference), with their own k, c, l(0)
        qe = np.empty((m + 1, 3))
        dqe = np.empty((m + 1, 3))
        qe[:m], dqe[:m] = nodes.q_m[1:], nodes.dq_m_s[1:]
        # payload-anchored centre: a slow integral of the perceived payload's horizontal error
        # shifts the j = 0 spring's anchor, so steady pushes (wind, asymmetry) do not leave the
        # payload off its reference (the ring spring alone restores a displaced formation weakly)
        if CENTRE_TAU_S > 0 and beta >= 1.0 and obs.payload_position_m is not None and self._dt > 0:
            err = np.asarray(obs.payload_position_m, dtype=float)[:2] - np.asarray(ref.payload_ref_m, dtype=float)[:2]
            self._centre_i = np.clip(self._centre_i + err * self._dt / CENTRE_TAU_S, -CENTRE_MAX_M, CENTRE_MAX_M)
        qe[m], dqe[m] = q0, dq0
        qe[m, :2] -= self._centre_i
        hor = pts[1:, :2] - p_i[:2]
        w = np.ones(m + 1)
        w[:m] = (np.einsum("ij,ij->i", hor, hor) <= self.range_m ** 2)
        # a perceived robot that cannot be holding a cable of this formation is no transport
        # member: its hook not above the payload hook (q_j's formula is singular there: a robot
        # fallen to the ground gave a 600 N node spring, CONTROL.md) or farther from the payload
        # than the longest cable of the mission
        rel_nb = pts[1:] - pay
        member = (rel_nb[:, 0] ** 2 + rel_nb[:, 1] ** 2 <= self._member_r2) & (rel_nb[:, 2] >= MIN_DROP_M)
        w[:m] *= nb_w * member
        k_e = np.full(m + 1, gk["k_ij"])
        c_e = np.full(m + 1, gk["c_ij"])
        l_e = np.full(m + 1, self.design.l_ij0_m)
        k_e[m], c_e[m], l_e[m] = gk["k_track"], gk["c_track"], self.design.l_i00_m
        sp, dp = node_spring_terms(q_i, dq_i, qe, dqe, w, k_e, c_e, l_e)
        spring_nodes = k_d * sp
        damping_nodes = k_d * dp
        fric = np.zeros(3)
        fric[:2] = -k_d * gk["f_c"] * (dq_i - dq0)[:2]
        # separation (not in the paper): a perceived robot closer than sep_fraction x the design
        # nearest-neighbour spacing pushes this one away, k_sep N/m; the node net alone lets two
        # robots meet when one is held back (link loss: HOLD) or lost from view (CONTROL.md)
        sep = np.zeros(3)
        if gk["k_sep"] > 0 and m:
            d_sep = gk["sep_fraction"] * self._design_spacing_m
            dh = p_i[:2] - pts[1:, :2]
            dist = np.sqrt(np.einsum("ij,ij->i", dh, dh))
            near = (dist < d_sep) & (dist > 1e-3) & (w[:m] > 0)
            if np.any(near):
                sep[:2] = gk["k_sep"] * (((d_sep - dist[near]) / dist[near]) @ dh[near])

        # cable force: perceived, capped at capability; nominal share from the mission
        attached = bool(obs.attached)
        f_hat = np.zeros(3) if (obs.cable_force_n is None or not attached) else np.asarray(obs.cable_force_n, float)
        t_mag = math.sqrt(float(f_hat @ f_hat))
        t_nom = self.design.nominal_tension_n(self.i, obs.t_s) if attached else 0.0
        dt = 0.0 if self._t_last is None else max(0.0, min(0.1, obs.t_s - self._t_last))
        f_filt = self._force_filtered(obs.t_s, f_hat)
        t_filt = math.sqrt(float(f_filt @ f_filt))
        f_capped = f_filt * (min(1.0, self.f_max_n / t_filt) if t_filt > 1e-9 else 0.0)
        # a robot pulled harder than its planned share sinks, one pulled less climbs to take
        # load - the latter only while the payload should hang (beta), so that a payload
        # resting on the ground or the platform is never lifted ahead of the reference
        lo, hi = -MAX_YIELD_M * beta * CLIMB_SHARE, MAX_YIELD_M
        yield_p = (t_filt - min(t_nom, self.f_max_n)) / gk["k_yield"]
        if YIELD_TAU_S > 0 and attached and beta >= 1.0 and dt > 0:
            # integral on the VERTICAL share: the vertical components of all cables sum to the
            # payload's weight (+ M a_z), so the errors of all robots sum to ~0 and the common
            # mode does not drift; only the redundant (diagonal) modes are corrected
            a_z = float(np.asarray(ref.q0_acc_m_s2, dtype=float)[2])
            tz_nom = t_nom * (1.0 + a_z / self.g) * self.yield_ratio ** -1
            ez = max(0.0, -float(f_filt[2])) - tz_nom
            self._yield_i_m += ez / gk["k_yield"] * dt / YIELD_TAU_S
            # the common mode (all robots sinking/climbing together) is neutral to the share
            # errors: anchor it on the perceived payload's altitude error (the same on every robot)
            if obs.payload_position_m is not None and YIELD_Z_TAU_S > 0:
                ez_pay = float(obs.payload_position_m[2]) - float(ref.payload_ref_m[2])
                self._yield_i_m += min(max(ez_pay, -0.5), 0.5) * dt / YIELD_Z_TAU_S
            self._yield_i_m = min(max(self._yield_i_m, lo - yield_p), hi - yield_p)   # anti-windup
        elif dt > 0:
            # not integrating (payload resting, lifting off, lowered, cable released): fade out;
            # never pushed by the limits here, or a resting payload's negative P would leave a
            # positive (sinking) integral behind at lift-off (measured: hover_short lift-off delayed)
            self._yield_i_m *= max(0.0, 1.0 - dt / YIELD_FADE_S)
        yield_m = min(max(yield_p + self._yield_i_m, lo), hi)
        l_i0 = self.l_i0_design + yield_m * self.yield_ratio

        # node <-> robot spring and damper (3-D, along the extended cable line)
        e = q_i - p_i
        l_i = math.sqrt(float(e @ e))
        if l_i > 1e-3:
            spring_robot = gk["k_i"] * (1.0 - l_i0 / l_i) * e
            damping_robot = gk["c_i"] / (l_i * l_i) * float(e @ (dq_i - v_i)) * e
        else:
            spring_robot = damping_robot = np.zeros(3)
        tension_ff = -beta * f_capped * np.array([gk["tension_ff"], gk["tension_ff"], gk["tension_ff_z"]])
        # vertical integral: drives the node-robot spring to rest in steady state, so the robot
        # holds l_i = l_i(0) whether the autopilot's hover-thrust estimate has learned the
        # cable share or not (it integrates the same steady error; the two agree at rest)
        if not self._sat:
            self._hold_n = min(max(self._hold_n + float(spring_robot[2]) * dt / HOLD_TAU_S, -self.f_max_n),
                               self.f_max_n)
        # horizontal integral: a steady push the springs do not know about (wind on the robot,
        # the autopilot's bias) would otherwise hold the robot off its virtual equilibrium by
        # F/stiffness (the formation's translation mode is only ~k_track/2 k_d ~ 2.5 N/m: ~1 m
        # in Beaufort 4). Integrating the robot's own horizontal virtual force drives it to zero
        # at rest, i.e. to where the law alone would put the robot (CONTROL.md, "Wind")
        if gk["tau_hor_s"] > 0 and not self._sat and dt > 0:
            f_virt = (spring_nodes + damping_nodes + fric + sep + spring_robot + damping_robot)[:2]
            hh = self._hold_hor_n + f_virt * dt / gk["tau_hor_s"]
            cap = HOR_HOLD_SHARE * self.f_max_n
            nh = math.hypot(hh[0], hh[1])
            self._hold_hor_n = hh * (cap / nh if nh > cap else 1.0)
        hold = np.array([self._hold_hor_n[0], self._hold_hor_n[1], self._hold_n])

        force = spring_nodes + damping_nodes + fric + sep + spring_robot + damping_robot + tension_ff + hold
        # PX4 turns an acceleration setpoint into thrust with its hover-thrust estimate, which
        # learns the vertical cable share not fed forward: it acts like a heavier robot, so a
        # force F needs a_sp = F / (m_i + that share / g) - horizontally as well (measured in full
        # physics: without this the 13 N horizontal feed-forward acted as ~19.5 N)
        m_eff = self.mass_kg + (1.0 - gk["tension_ff_z"]) * max(0.0, -float(f_filt[2])) / self.g
        a_raw = np.asarray(ref.q0_acc_m_s2, dtype=float) + force / m_eff
        a_sp, sat = saturate(a_raw.copy(), m_eff, self.max_thrust_n, self.tilt_max_rad, self.g)
        self._sat = sat
        terms = dict(spring_nodes=spring_nodes, damping_nodes=damping_nodes, friction=fric, separation=sep,
                     spring_robot=spring_robot, damping_robot=damping_robot, tension_ff=tension_ff, hold=hold,
                     k_d=k_d, beta=beta, m_eff=m_eff, centre_shift_m=self._centre_i.copy(), l_i=l_i, l_i0=l_i0, yield_m=yield_m, yield_i_m=self._yield_i_m, tension_n=t_mag,
                     tension_nominal_n=t_nom, neighbours_used=int(np.sum(w[:m])), saturated=sat,
                     a_unsaturated=a_raw)
        self.last_terms = terms
        return ControlOutput(acceleration_m_s2=a_sp, virtual_node_m=q_i, terms=terms)
