"""The dissipative law, compiled (numba): the only implementation of it.

One call per control step does the arithmetic (virtual nodes, node springs, centre integral,
separation, cable-force filter, tension admittance, node-robot spring, integrals, saturation);
~150 small numpy calls on 3-vectors cost ~130 us of fixed overhead per step where this costs a
few. `DissipativeController` (dissipative.py) prepares the inputs (payload point, neighbours).

State, gains, parameters and outputs are numpy structured records (`STATE`, `GAINS`, `PARAMS`,
`OUTPUT`) that the kernel reads and writes by field name (`st.hold_n`), the controller by the same
name (`controller.state["hold_n"]`). Chosen over a jitclass/structref because those cannot be
cached (every process would compile for seconds) and their attributes are slow from Python, and
over separate scalar arguments because state must be written in place; passing a record array
costs about as much as passing a plain array (~0.1 us). `OUTPUT` is all float64 so that
`OutputTerms` can read it by name through one flat view, lazily (numpy's own per-field access
on a record costs ~0.5 us a field, ~20 fields a step).

The law's fixed tunables are the module constants below (numba compiles them in; they are
discussed in docs/CONTROL.md). No fastmath, no parallel; cached next to this file.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numba import njit

from flightstack.control.design import MAX_DESIGN_INCLINATION

MIN_DROP_M = 0.3          # h_i - h_{n+1} floor: the q_i formula's denominator
MAX_YIELD_M = 1.0         # largest altitude the tension admittance may give away
CLIMB_SHARE = 1.0         # how far (share of MAX_YIELD_M) an under-loaded robot may climb
TENSION_TAU_S = 0.4       # low-pass of the perceived cable force (the admittance and feed-forward use it)
YIELD_TAU_S = 3.0         # integral of the vertical tension-share error in the admittance
YIELD_Z_TAU_S = 4.0       # payload-altitude anchor of that integral's common mode
YIELD_FADE_S = 2.0        # that integral fades out while it is not running
HOLD_TAU_S = 4.0          # vertical integral on the node-robot spring
CENTRE_TAU_S = 8.0        # payload-anchored centre integral
CENTRE_MAX_M = 3.0
HOR_HOLD_SHARE = 0.5      # horizontal integral capped at this share of f_max,i
THRUST_MAX_FRACTION = 0.9  # MPC_THR_MAX-like ceiling on total thrust
THRUST_MIN_FRACTION = 0.25  # keep some thrust (never command free fall)
SEP_ENVELOPE_FRACTION = 0.75  # separation damper at full strength this close (x design spacing)
VZ_BAND_TAU_S = 0.25      # vz_band_m_s: time constant of the pull back into the band (1 / PX4's MPC_Z_VEL_P_ACC 4)
AXIS_DEADBAND_M = 0.2     # bearing and ring-radius terms off this close to the payload axis (no direction there)
PULL_LEARN_TAU_S = 3.0    # unload_inward_ratio without pull_change_tau_s: low-pass of the pull the autopilot has learned
UNLOAD_RAMP = 0.25        # unload_inward_ratio: the inward push fades out over this much of the pull ratio below it
PAYLOAD_PULL_SHARE = 0.5  # k_payload: the pull capped at this share of f_max,i
PAYLOAD_PULL_TAU_S = 1.0  # k_payload: low-pass of the perceived payload error (unfiltered, the pull drives the payload's swing)

STATE = np.dtype([
    ("has_filt", np.bool_), ("force_filt_n", np.float64, 3),   # low-passed cable force
    ("has_t", np.bool_), ("t_last_s", np.float64),             # time of the last step
    ("hold_n", np.float64),                                    # vertical integral (N)
    ("hold_hor_n", np.float64, 2),                             # horizontal integral (N)
    ("yield_i_m", np.float64),                                 # admittance integral (m)
    ("centre_m", np.float64, 2),                               # payload-anchored centre shift (m)
    ("saturated", np.bool_),                                   # the last step was saturated
    ("banded", np.bool_),                                      # the last step's vertical was clipped by vz_band_m_s
    ("pull_slow_n", np.float64),                               # pull_change_tau_s (or unload_inward_ratio) low-pass of the filtered vertical cable force
    ("payload_err_m", np.float64, 2),                          # k_payload: low-passed horizontal payload error to its reference
    ("has_yield", np.bool_), ("yield_last_m", np.float64),     # yield_climb_m_s: the yield of the last step
])
GAINS = np.dtype([(k, np.float64) for k in (
    "k_ij", "c_ij", "k_i", "c_i", "f_c", "k_track", "c_track", "k_yield", "tension_ff", "tension_ff_z",
    "tau_hor_s", "neighbour_hold_s", "k_sep", "sep_fraction", "c_sep", "follow_speed_m_s", "k_bearing", "sep_z_weight",
    "k_radius", "climb_fade_m", "vz_band_m_s", "pull_change_tau_s", "pull_rise_share",
    "unload_inward_ratio", "unload_inward_vz_m_s",
    "node_drop_floor_m", "k_payload", "radius_nodes_incl", "node_rate_drop_share", "yield_climb_m_s",
    "sep_blind_scale", "sep_blind_down_share", "node_rest_map", "node_edge_fade", "cable_anchor_share")])
# The law's additions to the paper's equations (docs/CONTROL.md, "What we added"), each
# switchable by name (mission `controller.additions`); all True = `dissipative`, all False =
# `dissipative_paper`. The kernel reads the ones it computes; `DissipativeController` the rest.
ADDITION_NAMES = (
    "centre_integral",           # payload-anchored centre integral (shifts the j = 0 anchor)
    "load_share_integral",       # integral of the vertical tension share (+ payload-altitude anchor)
    "tension_admittance",        # l_i(0) yields with the tension above the nominal share
    "effective_mass",            # F / m_eff, m_eff = m_i + unfed vertical cable share / g
    "vertical_hold",             # vertical integral on the node-robot spring
    "centre_edge_gains",         # the j = 0 edge with its own gains k_track, c_track
    "tension_feedforward",       # -LPF(f_i), capped at f_max,i, horizontal (tension_ff_z vertical)
    "horizontal_integral",       # tau_hor_s integral of the virtual forces (gain 0 = off as well)
    "separation",                # k_sep, c_sep robot-robot barrier (gains 0 = off as well)
    "follow_filter",             # a neighbour off the reference velocity fades out (follow_speed_m_s 0 = off as well)
    "bearing",                   # k_bearing pull back to the design azimuth (gain 0 = off as well)
    "ring_radius",               # k_radius pull back to the design hook radius around the payload (gain 0 = off as well)
    "pull_change_feedforward",   # changes of the vertical cable pull fed forward, fading over pull_change_tau_s (gain 0 = off as well)
    "unload_inward_gate",        # the node-robot spring's inward horizontal push dropped on an unloaded cable (unload_inward_ratio 0 = off as well)
    "low_hook_node",             # a hook low over the payload point: drop floored at node_drop_floor_m, node kept on the layer (gain 0 = off as well)
    "payload_pull",              # k_payload pull along the perceived payload's horizontal error to its reference (gain 0 = off as well)
    "radius_nodes",              # nodes from the hook's horizontal offset at a fixed drop: the ring keeps its radius whatever the cable (radius_nodes_incl 0 = off as well)
    "mapped_rest_lengths",       # node-node rest lengths: one hook spacing mapped through the design cable lines at each edge (node_rest_map 0 = off as well)
    "neighbour_hold",            # lost LiDAR tracks held, fading, neighbour_hold_s
    "member_filter",             # w_ij = 0 for a perceived robot that cannot hold a cable
    "resting_payload",           # beta: nodes from the reference payload while it rests, take-off drop
    "reference_altitude_nodes",  # q_i, k_d from the reference payload altitude, not the perceived one
    "reference_payload_velocity",  # dq_i from the reference velocity, not the perceived payload's
)
ADDITIONS = np.dtype([(k, np.bool_) for k in ADDITION_NAMES])
PARAMS = np.dtype([(k, np.float64) for k in (
    "hook_below_m",        # cable hook below the robot centre
    "range_m",             # perception range (w_ij = 0 beyond it)
    "member_radius_m",     # a robot farther than this from the payload hook is no transport member
    "design_spacing_m",    # design nearest-neighbour distance (separation)
    "sep_full_m",          # separation damper at full strength this close (0: SEP_ENVELOPE_FRACTION x the design spacing)
    "bearing_rad",         # design azimuth of this robot seen from the payload (k_bearing)
    "radius_m",            # design horizontal hook-to-hook distance of this robot (k_radius)
    "l_ij0_m", "l_i00_m",  # node-node and node-centre rest lengths
    "l_i0_m",              # design node-robot rest length
    "yield_ratio",         # L_i / v_i: node-robot rest length per metre of yield
    "node_drop_m",         # radius_nodes: the drop that maps a neighbour's hook offset to its node (the nominal design drop)
    "own_node_drop_m",     # radius_nodes: the same for this robot's own node (its own cable's radius on the node ring)
    "yield_len_ratio",     # radius_nodes: node-robot rest length per metre of yield on that geometry
    "map_rest_m",          # node_rest_map: the hooks' rest spacing (m, horizontal) every node-node edge maps to the node layer
    "map_cable_m",         # node_rest_map: the nominal cable of that map (0: off)
    "map_rise_m",          # node_rest_map: the design node layer above the payload hook
    "rate_drop_m",         # node_rate_drop_share: the drop floor of this robot's own node velocity (share x its design drop; 0: off)
    "nb_rate_drop_m",      # the same for the neighbours' nodes (share x the nominal design drop)
    "blind_tan",           # sep_blind_scale: tan of the LiDAR's lower edge below level (a neighbour more than this x
                           # the horizontal distance above this robot cannot see it)
    "cable_m",             # cable_anchor_share: this robot's own nominal cable (the payload hook along it)
    "f_max_n",             # capability
    "mass_kg", "max_thrust_n", "tilt_max_rad", "gravity_m_s2")])
OUTPUT = np.dtype([(k, np.float64, 3) for k in (
    "acceleration_m_s2", "virtual_node_m", "spring_nodes", "damping_nodes", "friction", "separation",
    "bearing", "ring_radius", "payload_pull", "spring_robot", "damping_robot", "tension_ff", "hold", "a_unsaturated")]
    + [("centre_shift_m", np.float64, 2)]
    + [(k, np.float64) for k in ("k_d", "beta", "m_eff", "l_i", "l_i0", "yield_m", "yield_p_m", "yield_i_m", "tension_n",
                                 "tension_nominal_n", "neighbours_used", "saturated")])


def record(dtype: np.dtype, **values) -> np.ndarray:
    """A (1,) record array of `dtype` with the given fields (others 0); unknown names raise."""
    r = np.zeros(1, dtype)
    for k, v in values.items():
        r[k] = v
    return r


def _fields(dtype: np.dtype) -> dict:
    """name -> slice (vector field) or index (scalar) of an all-float64 record in its flat view."""
    assert all(dtype.fields[n][0].base == np.float64 for n in dtype.names)
    out = {}
    for name in dtype.names:
        sub, off = dtype.fields[name][:2]
        out[name] = slice(off // 8, off // 8 + sub.shape[0]) if sub.shape else off // 8
    return out


class OutputTerms(Mapping):
    """An OUTPUT record read by field name: vectors as (n,) array views, scalars as floats,
    `saturated` as bool, `neighbours_used` (the kernel's sum of edge weights) truncated to int.
    Lazy: a step pays only for the fields that are read (numpy's per-field access costs
    ~0.3 us each, and a step's caller reads a few of them)."""

    __slots__ = ("_flat",)
    _AT = _fields(OUTPUT)

    def __init__(self, out: np.ndarray):
        self._flat = np.frombuffer(out, np.float64)

    def __getitem__(self, name: str):
        at = self._AT[name]
        if type(at) is slice:
            return self._flat[at]
        v = float(self._flat[at])
        if name == "saturated":
            return v != 0.0
        return int(v) if name == "neighbours_used" else v

    def __iter__(self):
        return iter(self._AT)

    def __len__(self) -> int:
        return len(self._AT)

    def __repr__(self) -> str:
        return f"OutputTerms({dict(self)!r})"


@njit(cache=True)
def virtual_node(p, v, pay, pay_v, h_c, dh_c, q, dq, floor_m=0.0, rate_floor_m=0.0):
    """q_i (the cable line from the payload hook `pay` through the hook point p (3,), extended
    to the node layer h_c) and dq_i/dt, written into q, dq; returns k_d,i.

    floor_m 0: the drop h_i - h_{n+1} floored at MIN_DROP_M in the denominator only, as the
    paper's formula reads; a hook below the payload point then gets a node below itself (the
    node-robot spring pulls it further down). floor_m > 0 (`node_drop_floor_m`): the drop is
    floored at max(floor_m, MIN_DROP_M) and the floored drop is also the line's vertical, so the
    node stays on the layer h_c, out along the hook's horizontal offset.

    rate_floor_m > 0 (`node_rate_drop_share`): the node's horizontal velocity takes the rate of
    s = (h_c - h)/dz with dz floored at rate_floor_m: a hook below that drop moves its node
    sideways by rel_hor (h_c - h_p)/dz^2 per m/s of its own climb (the dz^2 term), which the
    node-robot damper sees; the floor bounds that gain at its value on the floor. q_i, k_d and
    the node's vertical velocity (the layer's) are unchanged."""
    rel0, rel1, rel2 = p[0] - pay[0], p[1] - pay[1], p[2] - pay[2]
    drel0, drel1, drel2 = v[0] - pay_v[0], v[1] - pay_v[1], v[2] - pay_v[2]
    if floor_m > 0.0:
        fl = max(floor_m, MIN_DROP_M)
        dz = max(rel2, fl)
        ddz = drel2 if rel2 > fl else 0.0
        zrel, dzrel = dz, ddz
    else:
        dz = max(rel2, MIN_DROP_M)
        ddz = drel2 if rel2 > MIN_DROP_M else 0.0
        zrel, dzrel = rel2, drel2
    up = h_c - p[2]
    s = up / dz
    ds = ((dh_c - v[2]) * dz - up * ddz) / (dz * dz)
    dsh = ds
    if rate_floor_m > dz:
        dsh = ((dh_c - v[2]) * rate_floor_m - up * ddz) / (rate_floor_m * rate_floor_m)
    q[0], q[1], q[2] = p[0] + s * rel0, p[1] + s * rel1, p[2] + s * zrel
    dq[0] = v[0] + dsh * rel0 + s * drel0
    dq[1] = v[1] + dsh * rel1 + s * drel1
    dq[2] = v[2] + ds * zrel + s * dzrel
    return min(max(dz / max(h_c - pay[2], MIN_DROP_M), 0.02), 1.0)


@njit(cache=True)
def radius_node(p, v, pay, pay_v, h_c, dh_c, drop_m, q, dq):
    """q_i for the `radius_nodes` addition: at the node layer h_c, horizontally the hook's offset
    from the payload hook scaled by (h_c - payload hook z) / drop_m, i.e. the cable line a hook at
    this radius would have at the fixed drop drop_m, whatever its own height: the node springs
    then hold the hook's horizontal radius, not its cable's direction. dq_i into dq; returns
    k_d = drop_m / (h_c - payload hook z) (clipped to [0.02, 1]), the paper's k_d at that drop, so
    that a hook displaced horizontally meets the same node-spring stiffness as on the design."""
    rise = h_c - pay[2]
    drise = dh_c - pay_v[2] if rise > MIN_DROP_M else 0.0
    rise = max(rise, MIN_DROP_M)
    s = rise / drop_m
    ds = drise / drop_m
    for k in range(2):
        rel = p[k] - pay[k]
        q[k] = pay[k] + s * rel
        dq[k] = pay_v[k] + ds * rel + s * (v[k] - pay_v[k])
    q[2] = h_c
    dq[2] = dh_c
    return min(max(drop_m / rise, 0.02), 1.0)


@njit(cache=True)
def node_springs(q_i, dq_i, q_e, dq_e, w, k, c, l0):
    """Horizontal virtual springs and dampers on node q_i from the nodes q_e (M, 3), per unit k_d:
    spring -sum k w (1 - l0/l) d, damper -sum c w/l^2 (d.dd) d, d = (q_i - q_e)_hor, l = |d|
    (edges with w = 0 or l < 1 mm are skipped). Returns (spring_x, spring_y, damper_x, damper_y)."""
    return node_springs_rest(q_i, dq_i, q_e, dq_e, w, w, k, c, np.full(q_e.shape[0], l0))


@njit(cache=True)
def _map_scale(x, y, cable_m, rise_m):
    """The design cable line's node map at a hook offset (x, y) from the payload hook: the node
    lies at (x, y) x rise / drop, drop = sqrt(cable^2 - rho^2) (rho capped as the design caps it)."""
    rho = min(math.sqrt(x * x + y * y), MAX_DESIGN_INCLINATION * cable_m)
    return rise_m / math.sqrt(cable_m * cable_m - rho * rho)


@njit(cache=True)
def mapped_rest_lengths(p_i, hook, pay, w, rest_m, cable_m, rise_m, out):
    """`mapped_rest_lengths` (node_rest_map): the rest length of each node-node edge (i, j) with
    w[j] > 0, written into out (M,): the node-layer length of a hook pair rest_m apart, centred
    on the two hooks' horizontal midpoint about the payload hook `pay` and along their line,
    mapped through the design cable lines (_map_scale). On a disc the outer nodes lie ~1.4x
    farther apart than the inner ones (their cables lean); one node-layer rest length fits the
    outer ring and compresses every inner edge."""
    for j in range(hook.shape[0]):
        out[j] = 0.0
        if not w[j] > 0.0:
            continue
        e0, e1 = p_i[0] - hook[j, 0], p_i[1] - hook[j, 1]
        n = math.sqrt(e0 * e0 + e1 * e1)
        if n < 1e-6:
            continue
        e0, e1 = 0.5 * rest_m * e0 / n, 0.5 * rest_m * e1 / n
        c0 = 0.5 * (p_i[0] + hook[j, 0]) - pay[0]
        c1 = 0.5 * (p_i[1] + hook[j, 1]) - pay[1]
        sa = _map_scale(c0 + e0, c1 + e1, cable_m, rise_m)
        sb = _map_scale(c0 - e0, c1 - e1, cable_m, rise_m)
        d0 = sa * (c0 + e0) - sb * (c0 - e0)
        d1 = sa * (c1 + e1) - sb * (c1 - e1)
        out[j] = math.sqrt(d0 * d0 + d1 * d1)


@njit(cache=True)
def edge_fade(d_m, rest_m, range_m):
    """node_edge_fade: an edge's weight at hook distance d_m: 1 up to rest_m, falling linearly to 0
    at range_m."""
    if d_m <= rest_m:
        return 1.0
    return min(max((range_m - d_m) / max(range_m - rest_m, 1e-3), 0.0), 1.0)


@njit(cache=True)
def node_springs_rest(q_i, dq_i, q_e, dq_e, w, w_c, k, c, l0s):
    """node_springs with a rest length per edge (l0s (M,)), the springs weighted by w, the dampers by w_c."""
    sx = sy = dx = dy = 0.0
    for j in range(q_e.shape[0]):
        e0 = q_i[0] - q_e[j, 0]
        e1 = q_i[1] - q_e[j, 1]
        l2 = e0 * e0 + e1 * e1
        if not (w_c[j] > 0.0 and l2 > 1e-6):
            continue
        a = k * w[j] * (1.0 - l0s[j] / math.sqrt(l2))
        b = c * w_c[j] * (e0 * (dq_i[0] - dq_e[j, 0]) + e1 * (dq_i[1] - dq_e[j, 1])) / l2
        sx -= a * e0
        sy -= a * e1
        dx -= b * e0
        dy -= b * e1
    return sx, sy, dx, dy


@njit(cache=True)
def saturate(ax, ay, az, mass_kg, max_thrust_n, tilt_max_rad, g):
    """Clip an acceleration setpoint (gravity excluded) to what the robot can fly: vertical
    first (thrust floor THRUST_MIN_FRACTION g, ceiling THRUST_MAX_FRACTION of the thrust), then
    horizontal within the tilt limit and the remaining thrust. Returns (ax, ay, az, saturated)."""
    s2 = az + g
    s_max = THRUST_MAX_FRACTION * max_thrust_n / mass_kg
    sz = min(max(s2, THRUST_MIN_FRACTION * g), s_max)
    h = math.hypot(ax, ay)
    h_max = min(sz * math.tan(tilt_max_rad), math.sqrt(max(s_max * s_max - sz * sz, 0.0)))
    sat = sz != s2 or h > h_max
    if h > h_max:
        ax *= h_max / h
        ay *= h_max / h
    return ax, ay, sz - g, sat


@njit(cache=True)
def separation_force(x_m, v_m_s, pts, pts_v, w, k_sep, c_sep, d_sep, d_min, wz, out):
    """The damped robot-robot barrier (the `separation` addition; the formation baseline's
    `sep_share`), added into out (3,) as a force (N): for each point j of pts (M, 3) with w[j] > 0
    closer than d_sep to x_m, a spring k_sep (d_sep - d) plus a damper c_sep s on the closing speed
    (velocities v_m_s, pts_v), s ramping 0 -> 1 from d_sep to d_min (a step at d_sep if
    d_min >= d_sep); d and the push direction with the vertical offset weighted by wz."""
    for j in range(pts.shape[0]):
        dh0, dh1, dh2 = x_m[0] - pts[j, 0], x_m[1] - pts[j, 1], wz * (x_m[2] - pts[j, 2])
        dist = math.sqrt(dh0 * dh0 + dh1 * dh1 + dh2 * dh2)
        if 1e-3 < dist < d_sep and w[j] > 0:
            n0, n1, n2 = dh0 / dist, dh1 / dist, dh2 / dist
            f = k_sep * (d_sep - dist)
            if c_sep > 0:
                closing = -(n0 * (v_m_s[0] - pts_v[j, 0]) + n1 * (v_m_s[1] - pts_v[j, 1])
                            + n2 * wz * (v_m_s[2] - pts_v[j, 2]))
                s = min(1.0, (d_sep - dist) / max(d_sep - d_min, 1e-3))
                f += c_sep * s * closing
            out[0] += f * n0
            out[1] += f * n1
            out[2] += f * n2


@njit(cache=True)
def dissipative_step(x_m, v_m_s, nb_p, nb_v, nb_w, pay, pay_v, q0_m, dq0_m_s, acc_ref, pay_ref_m,
                     pay_seen, pay_obs, f_hat, t_s, beta, drop, ddrop, t_nom, attached, gains, params, state,
                     additions):
    """One step of the law for one robot (dissipative.py's module doc and docs/CONTROL.md).

    x_m, v_m_s: own position/velocity; nb_p, nb_v (M, 3), nb_w (M,): neighbour points (robot
    centres) and weights; pay, pay_v: payload hook point and velocity the nodes use; q0_m,
    dq0_m_s, acc_ref: the reference (before the resting drop); pay_ref_m: payload reference;
    pay_obs (3,): perceived payload centre if pay_seen; f_hat: perceived cable force (0 when
    unknown); beta: hanging factor; drop, ddrop: resting drop of the layout and its rate; t_nom:
    nominal tension. gains (GAINS), params (PARAMS), additions (ADDITIONS): (1,) records; state
    (STATE, (1,)) is updated in place. Returns an OUTPUT (1,) record."""
    g, p, st, ad = gains[0], params[0], state[0], additions[0]
    out = np.zeros(1, OUTPUT)
    o = out[0]
    m = nb_p.shape[0]
    grav = p.gravity_m_s2
    f_max = p.f_max_n
    p_i = np.empty(3)                        # own cable hook
    p_i[0], p_i[1], p_i[2] = x_m[0], x_m[1], x_m[2] - p.hook_below_m
    h_c = q0_m[2] - drop
    dh_c = dq0_m_s[2] - ddrop
    dt = min(0.1, max(0.0, t_s - st.t_last_s)) if st.has_t else 0.0
    # virtual nodes: this robot, then the neighbours' hooks
    q_i = o.virtual_node_m
    dq_i = np.empty(3)
    # low_hook_node (not in the paper, off by default): a hook within node_drop_floor_m over the
    # payload point (a robot dragged down by a sinking payload, the reference altitude above it)
    # keeps its node on the layer instead of below itself, so the node-robot spring lifts it
    floor_m = g.node_drop_floor_m if ad.low_hook_node else 0.0
    fixed = ad.radius_nodes and g.radius_nodes_incl > 0 and p.node_drop_m > 0 and p.own_node_drop_m > 0
    if fixed:
        k_d = radius_node(p_i, v_m_s, pay, pay_v, h_c, dh_c, p.own_node_drop_m, q_i, dq_i)
    else:
        k_d = virtual_node(p_i, v_m_s, pay, pay_v, h_c, dh_c, q_i, dq_i, floor_m, p.rate_drop_m)
    q_e = np.empty((m, 3))
    dq_e = np.empty((m, 3))
    hook = np.empty((m, 3))
    w = np.empty(m)
    w_sep = np.empty(m)
    r2 = p.range_m * p.range_m
    mem_r2 = p.member_radius_m * p.member_radius_m
    used = 0.0
    for j in range(m):
        hook[j, 0], hook[j, 1], hook[j, 2] = nb_p[j, 0], nb_p[j, 1], nb_p[j, 2] - p.hook_below_m
        if fixed:
            radius_node(hook[j], nb_v[j], pay, pay_v, h_c, dh_c, p.node_drop_m, q_e[j], dq_e[j])
        else:
            virtual_node(hook[j], nb_v[j], pay, pay_v, h_c, dh_c, q_e[j], dq_e[j], floor_m, p.nb_rate_drop_m)
        # w_ij: within perception range, a transport member (hook above the payload hook and
        # within the longest cable of it: q_j is singular below), times the hold fade
        h0, h1 = hook[j, 0] - p_i[0], hook[j, 1] - p_i[1]
        r0, r1, rz = hook[j, 0] - pay[0], hook[j, 1] - pay[1], hook[j, 2] - pay[2]
        member = (r0 * r0 + r1 * r1 <= mem_r2 and rz >= MIN_DROP_M) or not ad.member_filter
        w[j] = nb_w[j] if (h0 * h0 + h1 * h1 <= r2 and member) else 0.0
        w_sep[j] = w[j]
        if ad.follow_filter and g.follow_speed_m_s > 0 and w[j] > 0:
            # a neighbour that does not follow the reference (an autopilot in HOLD, a failing
            # robot) is let go by the node springs, faded out between 1x and 2x follow_speed
            u0, u1 = nb_v[j, 0] - dq0_m_s[0], nb_v[j, 1] - dq0_m_s[1]
            lag = math.sqrt(u0 * u0 + u1 * u1) / g.follow_speed_m_s
            w[j] *= min(1.0, max(0.0, 2.0 - lag))
        used += w[j]
    # payload-anchored centre integral, then the centre edge j = 0 (q_0, shifted)
    if ad.centre_integral and beta >= 1.0 and pay_seen and dt > 0:
        for k in range(2):
            c = st.centre_m[k] + (pay_obs[k] - pay_ref_m[k]) * dt / CENTRE_TAU_S
            st.centre_m[k] = min(max(c, -CENTRE_MAX_M), CENTRE_MAX_M)
    q0 = np.empty((1, 3))
    dq0 = np.empty((1, 3))
    q0[0, 0], q0[0, 1], q0[0, 2] = q0_m[0] - st.centre_m[0], q0_m[1] - st.centre_m[1], h_c
    dq0[0, 0], dq0[0, 1], dq0[0, 2] = dq0_m_s[0], dq0_m_s[1], dh_c
    if ad.mapped_rest_lengths and g.node_rest_map > 0 and p.map_cable_m > 0 and not fixed:
        l0s = np.empty(m)
        mapped_rest_lengths(p_i, hook, pay, w, p.map_rest_m, p.map_cable_m, p.map_rise_m, l0s)
        w_edge = w
        if g.node_edge_fade > 0:
            # node_edge_fade: an edge's spring fades out from the hooks' rest spacing to the
            # perception range, so a neighbour coming into range adds no step of attraction (its
            # damper stays: it takes energy out, and the faded dampers let the payload swing on)
            w_edge = np.empty(m)
            for j in range(m):
                h0, h1 = hook[j, 0] - p_i[0], hook[j, 1] - p_i[1]
                w_edge[j] = w[j] * edge_fade(math.sqrt(h0 * h0 + h1 * h1), p.map_rest_m, p.range_m)
        sx, sy, dx, dy = node_springs_rest(q_i, dq_i, q_e, dq_e, w_edge, w, g.k_ij, g.c_ij, l0s)
    else:
        sx, sy, dx, dy = node_springs(q_i, dq_i, q_e, dq_e, w, g.k_ij, g.c_ij, p.l_ij0_m)
    k0, c0 = (g.k_track, g.c_track) if ad.centre_edge_gains else (g.k_ij, g.c_ij)
    sx0, sy0, dx0, dy0 = node_springs(q_i, dq_i, q0, dq0, np.ones(1), k0, c0, p.l_i00_m)
    sn, dn, fr, sep = o.spring_nodes, o.damping_nodes, o.friction, o.separation
    sn[0], sn[1] = k_d * (sx + sx0), k_d * (sy + sy0)
    dn[0], dn[1] = k_d * (dx + dx0), k_d * (dy + dy0)
    fr[0] = -k_d * g.f_c * (dq_i[0] - dq0_m_s[0])
    fr[1] = -k_d * g.f_c * (dq_i[1] - dq0_m_s[1])
    # separation (not in the paper, off by default): a damped barrier inside sep_fraction x the
    # design spacing: a spring k_sep (d_sep - d) plus a damper on the rate of the distance,
    # c_sep s closing, s ramping 0 -> 1 from d_sep to SEP_ENVELOPE_FRACTION x the spacing (or
    # sep_full_m, from the own airframe, when set); both
    # zero at d_sep (no step there), and the damper takes the energy out both ways (a spring
    # alone sends the pair back out as fast as it came in: in and out of contact). d is the
    # hook distance with the vertical part weighted by sep_z_weight (0: horizontal; 1: 3-D, the
    # prop envelopes are spheres), and the push is along that same direction
    if ad.separation and (g.k_sep > 0 or g.c_sep > 0):
        d_min = p.sep_full_m if p.sep_full_m > 0 else SEP_ENVELOPE_FRACTION * p.design_spacing_m
        separation_force(p_i, v_m_s, hook, nb_v, w_sep, g.k_sep, g.c_sep, g.sep_fraction * p.design_spacing_m,
                         d_min, g.sep_z_weight, sep)
        # sep_blind_scale (off by default): a neighbour so far above that this robot lies below its
        # LiDAR's lower edge cannot see it, so its own barrier does not act: this robot's barrier
        # against it is scaled by sep_blind_scale (2: both shares); sep_blind_down_share of the
        # added part pushes this robot down (away from the one above) instead of sideways
        if g.sep_blind_scale > 1.0:
            w_blind = np.zeros(m)
            bt2 = p.blind_tan * p.blind_tan
            for j in range(m):
                dz = hook[j, 2] - p_i[2]
                b0, b1 = hook[j, 0] - p_i[0], hook[j, 1] - p_i[1]
                if w_sep[j] > 0 and dz > 0 and dz * dz > bt2 * (b0 * b0 + b1 * b1):
                    w_blind[j] = 1.0
            extra = g.sep_blind_scale - 1.0
            down = min(max(g.sep_blind_down_share, 0.0), 1.0)
            if down <= 0:
                separation_force(p_i, v_m_s, hook, nb_v, w_blind, extra * g.k_sep, extra * g.c_sep,
                                 g.sep_fraction * p.design_spacing_m, d_min, g.sep_z_weight, sep)
            else:
                e = np.zeros(3)
                separation_force(p_i, v_m_s, hook, nb_v, w_blind, extra * g.k_sep, extra * g.c_sep,
                                 g.sep_fraction * p.design_spacing_m, d_min, g.sep_z_weight, e)
                sep[0] += (1.0 - down) * e[0]
                sep[1] += (1.0 - down) * e[1]
                sep[2] += (1.0 - down) * e[2] - down * math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    # bearing (not in the paper, off by default): a tangential pull back to this robot's design
    # azimuth around the payload the nodes use, k_bearing x the azimuth error (wrapped): the ring's
    # rotation is otherwise free (friction damps it, nothing restores it)
    brg = o.bearing
    if ad.bearing and g.k_bearing > 0:
        r0, r1 = p_i[0] - pay[0], p_i[1] - pay[1]
        rr = math.sqrt(r0 * r0 + r1 * r1)
        if rr > AXIS_DEADBAND_M:
            err = math.atan2(r1, r0) - p.bearing_rad
            err = math.atan2(math.sin(err), math.cos(err))
            brg[0] = g.k_bearing * err * r1 / rr
            brg[1] = -g.k_bearing * err * r0 / rr
    # ring radius (not in the paper, off by default): a radial pull to the design hook radius
    # around the perceived payload, k_radius x (r_design - r), while the payload hangs. The node
    # springs hold the design cable *direction*, so with unknown cable lengths the ring's radius
    # scales with each cable (a 0.6 x cable closes 40 % in); this holds the radius itself
    rad = o.ring_radius
    if ad.ring_radius and g.k_radius > 0 and pay_seen and beta >= 1.0 and attached:
        r0, r1 = p_i[0] - pay[0], p_i[1] - pay[1]
        rr = math.sqrt(r0 * r0 + r1 * r1)
        if rr > AXIS_DEADBAND_M:
            f = beta * g.k_radius * (p.radius_m - rr)
            rad[0] = f * r0 / rr
            rad[1] = f * r1 / rr
    # payload pull (not in the paper, off by default): k_payload x the perceived payload's
    # horizontal error to its reference, low-passed (PAYLOAD_PULL_TAU_S; unseen: the error decays
    # to 0), capped at PAYLOAD_PULL_SHARE f_max,i, while it hangs. The formation's translation is
    # otherwise held only by the centre springs (~k_track/2 x k_d per robot) and two integrals.
    # Every robot perceives the same payload, so all pull the same way
    ppl = o.payload_pull
    pe = st.payload_err_m
    if ad.payload_pull and g.k_payload > 0 and beta >= 1.0 and attached:
        if dt > 0:
            al = min(1.0, dt / PAYLOAD_PULL_TAU_S)
            for k in range(2):
                pe[k] += al * ((pay_ref_m[k] - pay_obs[k] if pay_seen else 0.0) - pe[k])
        e0, e1 = g.k_payload * pe[0], g.k_payload * pe[1]
        en = math.hypot(e0, e1)
        sc = PAYLOAD_PULL_SHARE * f_max / en if en > PAYLOAD_PULL_SHARE * f_max else 1.0
        ppl[0], ppl[1] = e0 * sc, e1 * sc
    else:
        pe[0] = pe[1] = 0.0
    # cable force: low-passed (the quasi-static pull), capped at capability
    t_mag = math.sqrt(f_hat[0] * f_hat[0] + f_hat[1] * f_hat[1] + f_hat[2] * f_hat[2])
    ff = st.force_filt_n
    if not st.has_filt:
        ff[:] = f_hat
        st.pull_slow_n = ff[2]
        st.has_filt = True
    elif st.has_t and t_s > st.t_last_s:
        al = min(1.0, (t_s - st.t_last_s) / TENSION_TAU_S)
        for k in range(3):
            ff[k] += al * (f_hat[k] - ff[k])
        if g.pull_change_tau_s > 0:
            st.pull_slow_n += min(1.0, (t_s - st.t_last_s) / g.pull_change_tau_s) * (ff[2] - st.pull_slow_n)
        elif g.unload_inward_ratio > 0:
            st.pull_slow_n += min(1.0, (t_s - st.t_last_s) / PULL_LEARN_TAU_S) * (ff[2] - st.pull_slow_n)
    st.has_t = True
    st.t_last_s = t_s
    t_filt = math.sqrt(ff[0] * ff[0] + ff[1] * ff[1] + ff[2] * ff[2])
    cap_f = min(1.0, f_max / t_filt) if t_filt > 1e-9 else 0.0
    # tension admittance: pulled harder than the nominal share -> sink, less -> climb (only
    # while hanging); integral on the vertical share, anchored on the payload's altitude error
    lo, hi = -MAX_YIELD_M * beta * CLIMB_SHARE, MAX_YIELD_M
    if g.climb_fade_m > 0 and pay_seen:
        # no climbing after a payload that is above its reference (thrown up, its cables slack)
        lo *= min(max(1.0 - (pay_obs[2] - pay_ref_m[2]) / g.climb_fade_m, 0.0), 1.0)
    yield_p = (t_filt - min(t_nom, f_max)) / g.k_yield if ad.tension_admittance else 0.0
    yi = st.yield_i_m
    if not ad.load_share_integral:
        yi = 0.0
    elif attached and beta >= 1.0 and dt > 0:
        tz_nom = t_nom * (1.0 + acc_ref[2] / grav) / p.yield_ratio
        yi += (max(0.0, -ff[2]) - tz_nom) / g.k_yield * dt / YIELD_TAU_S
        if pay_seen:
            yi += min(max(pay_obs[2] - pay_ref_m[2], -0.5), 0.5) * dt / YIELD_Z_TAU_S
        elif g.cable_anchor_share > 0 and p.cable_m > 0 and t_filt > 1e-9 and t_filt >= g.cable_anchor_share * t_nom:
            # cable_anchor_share (not in the paper, off by default): the camera does not see the
            # payload (beyond its range: swarm_500's hooks are 27-40 m above it), so the anchor
            # takes the payload hook's altitude along the own taut cable: own hook + the own
            # nominal cable along the low-passed pull's direction, against the reference hook
            z_hook = p_i[2] + p.cable_m * ff[2] / t_filt
            yi += min(max(z_hook - pay[2], -0.5), 0.5) * dt / YIELD_Z_TAU_S
        yi = min(max(yi, lo - yield_p), hi - yield_p)
    elif dt > 0:
        yi *= max(0.0, 1.0 - dt / YIELD_FADE_S)
    st.yield_i_m = yi
    yield_m = min(max(yield_p + yi, lo), hi)
    if g.yield_climb_m_s > 0:
        # climb-rate bound (not in the paper, off by default): the admittance's climb (yield
        # falling) at most yield_climb_m_s: a cable that goes slack drops the filtered tension
        # by its share or more within ~TENSION_TAU_S, i.e. asks for (T - 0) / k_yield of climb
        # (0.8-1.7 m on the faults ring) in ~0.4 s, and the robot climbs into its slack cable
        if st.has_yield and dt > 0:
            yield_m = max(yield_m, st.yield_last_m - g.yield_climb_m_s * dt)
        st.has_yield = True
        st.yield_last_m = yield_m
    l_i0 = p.l_i0_m + yield_m * (p.yield_len_ratio if fixed else p.yield_ratio)
    # node <-> robot spring and damper (3-D, along the extended cable line)
    e0, e1, e2 = q_i[0] - p_i[0], q_i[1] - p_i[1], q_i[2] - p_i[2]
    l_i = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    sr, dr = o.spring_robot, o.damping_robot
    if l_i > 1e-3:
        ks = g.k_i * (1.0 - l_i0 / l_i)
        kc = g.c_i / (l_i * l_i) * (e0 * (dq_i[0] - v_m_s[0]) + e1 * (dq_i[1] - v_m_s[1])
                                    + e2 * (dq_i[2] - v_m_s[2]))
        sr[0], sr[1], sr[2] = ks * e0, ks * e1, ks * e2
        dr[0], dr[1], dr[2] = kc * e0, kc * e1, kc * e2
    # unloaded cable (not in the paper, off by default): the robot's vertical pull has fallen
    # below unload_inward_ratio x the slow pull the autopilot has learned, so it has thrust to
    # spare and climbs; the node-robot spring pulls it back along its cable line, down *and in*,
    # and the slack cable does not resist the inward part. The spring's and damper's horizontal component towards the payload axis fades
    # out over UNLOAD_RAMP of the ratio below it; the vertical part (down) stays
    # (unload_inward_vz_m_s > 0: only while the payload hangs (beta 1) and the node layer's
    # reference climbs or sinks slower than that: not in the lift-off, the lift and the lowering,
    # where the pull changes with the lift itself)
    steady = g.unload_inward_vz_m_s <= 0 or (beta >= 1.0 and abs(dh_c) < g.unload_inward_vz_m_s)
    if (ad.unload_inward_gate and g.unload_inward_ratio > 0 and attached and st.pull_slow_n < 0.0
            and l_i > 1e-3 and steady):
        ratio = min(max(ff[2], st.pull_slow_n), 0.0) / st.pull_slow_n
        keep = min(max((ratio - g.unload_inward_ratio) / UNLOAD_RAMP + 1.0, 0.0), 1.0)
        r0, r1 = p_i[0] - pay[0], p_i[1] - pay[1]
        rr = math.sqrt(r0 * r0 + r1 * r1)
        if keep < 1.0 and rr > AXIS_DEADBAND_M:
            u0, u1 = r0 / rr, r1 / rr
            for f in (sr, dr):
                radial = f[0] * u0 + f[1] * u1
                if radial < 0.0:
                    f[0] -= (1.0 - keep) * radial * u0
                    f[1] -= (1.0 - keep) * radial * u1
    tff = o.tension_ff
    if ad.tension_feedforward:
        tff[0] = -beta * ff[0] * cap_f * g.tension_ff
        tff[1] = -beta * ff[1] * cap_f * g.tension_ff
        tff[2] = -beta * ff[2] * cap_f * g.tension_ff_z
    # pull change (not in the paper, off by default): the autopilot's hover-thrust estimate (and
    # m_eff below) carry the vertical cable pull it has learned, slowly; a change of the pull (a
    # cable unloading at the end of the lift, in a swing) is thrust the robot suddenly has too
    # much or too little: it would climb on an unloading cable, and the node-robot spring that
    # pulls it back down along its cable line pushes it in towards the payload axis. The change
    # against its pull_change_tau_s low-pass is fed forward (capped at f_max), so only the learned
    # steady part is left to the autopilot; of a growing pull only pull_rise_share is fed (0: the
    # robot still gives way to a snatch as before, and is only kept from climbing on an unloading cable)
    pull_fed = ad.pull_change_feedforward and g.pull_change_tau_s > 0
    if pull_fed:
        dp = min(max(ff[2] - st.pull_slow_n, -f_max), f_max)
        if dp < 0.0:                      # the pull grows: this share of it (0: only unloading is fed)
            dp *= g.pull_rise_share
        tff[2] -= beta * dp
    # integrals (frozen while the last step was saturated; the vertical one also while it was banded)
    if not st.saturated:
        if ad.vertical_hold and not st.banded:
            st.hold_n = min(max(st.hold_n + sr[2] * dt / HOLD_TAU_S, -f_max), f_max)
        if ad.horizontal_integral and g.tau_hor_s > 0 and dt > 0:
            hh0 = st.hold_hor_n[0] + (sn[0] + dn[0] + fr[0] + sep[0] + brg[0] + rad[0] + sr[0] + dr[0]) * dt / g.tau_hor_s
            hh1 = st.hold_hor_n[1] + (sn[1] + dn[1] + fr[1] + sep[1] + brg[1] + rad[1] + sr[1] + dr[1]) * dt / g.tau_hor_s
            cap = HOR_HOLD_SHARE * f_max
            nh = math.hypot(hh0, hh1)
            sc = cap / nh if nh > cap else 1.0
            st.hold_hor_n[0], st.hold_hor_n[1] = hh0 * sc, hh1 * sc
    hold = o.hold
    hold[0], hold[1], hold[2] = st.hold_hor_n[0], st.hold_hor_n[1], st.hold_n
    # a_sp = a_ref + F / m_eff (m_eff: the autopilot's hover thrust has learned the vertical
    # cable share that is not fed forward), then the thrust/tilt limits
    if ad.effective_mass:
        # the pull the autopilot has learned: with the pull-change feed-forward, its slow part
        pull_n = max(0.0, -(st.pull_slow_n if pull_fed else ff[2]))
        m_eff = p.mass_kg + (1.0 - (g.tension_ff_z if ad.tension_feedforward else 0.0)) * pull_n / grav
    else:
        m_eff = p.mass_kg
    a_raw = o.a_unsaturated
    for k in range(3):
        a_raw[k] = acc_ref[k] + (sn[k] + dn[k] + fr[k] + sep[k] + brg[k] + rad[k] + ppl[k] + sr[k] + dr[k] + tff[k] + hold[k]) / m_eff
    az_law = a_raw[2]
    banded = False
    if g.vz_band_m_s > 0 and attached:
        # vertical speed band (not in the paper, off by default): the law's vertical acceleration
        # clipped so that the robot's vertical speed returns into vz_band_m_s around the node
        # layer's at 1/VZ_BAND_TAU_S; a robot far below its node on a short or slack cable
        # otherwise climbs at 2-3 m/s and snatches the payload up (docs/CONTROL.md)
        lo_a = (dh_c - g.vz_band_m_s - v_m_s[2]) / VZ_BAND_TAU_S
        hi_a = (dh_c + g.vz_band_m_s - v_m_s[2]) / VZ_BAND_TAU_S
        az_law = min(max(az_law, lo_a), hi_a)
        banded = az_law != a_raw[2]
    ax, ay, az, sat = saturate(a_raw[0], a_raw[1], az_law, m_eff, p.max_thrust_n, p.tilt_max_rad, grav)
    a_sp = o.acceleration_m_s2
    a_sp[0], a_sp[1], a_sp[2] = ax, ay, az
    st.saturated = sat
    st.banded = banded
    o.centre_shift_m[0], o.centre_shift_m[1] = st.centre_m[0], st.centre_m[1]
    o.k_d, o.m_eff, o.l_i, o.l_i0, o.yield_m, o.yield_i_m, o.tension_n = k_d, m_eff, l_i, l_i0, yield_m, yi, t_mag
    o.yield_p_m = yield_p
    o.beta, o.tension_nominal_n, o.neighbours_used = beta, t_nom, used
    o.saturated = 1.0 if sat else 0.0
    return out


@njit(cache=True)
def hold_step(cur_id, cur_p, cur_v, pay, pay_v, t_s, hold_s, merge2, mem_id, mem_rel, mem_t, n_mem):
    """The `neighbour_hold` memory's step: tracked neighbours (weight 1) plus the held ones.

    The memory (mem_id, mem_rel (cap, 3), mem_t; rows 0..n_mem-1 in use, in the order the track
    ids were first remembered) keeps each track's last position relative to the payload point
    `pay` and when it was last tracked. Every tracked neighbour (cur_id, cur_p (M, 3)) is written
    into it (its row updated in place, or appended: capacity n_mem + M is the caller's); the rows
    not tracked now are the held ones, at pay + rel while 0 <= age < hold_s with weight
    1 - age/hold_s, dropped from the memory once aged out or a track is closer than sqrt(merge2)
    (the tracker re-acquired it under a new id). Returns stacked (points, velocities (held:
    pay_v), weights, rows in use)."""
    m = cur_p.shape[0]
    tracked = np.zeros(n_mem + m, dtype=np.bool_)
    for j in range(m):
        tid = cur_id[j]
        r = 0
        while r < n_mem and mem_id[r] != tid:
            r += 1
        if r == n_mem:
            mem_id[r] = tid
            n_mem += 1
        for c in range(3):
            mem_rel[r, c] = cur_p[j, c] - pay[c]
        mem_t[r] = t_s
        tracked[r] = True
    hp = np.empty((n_mem, 3))
    hw = np.empty(n_mem)
    k = 0
    n_keep = 0
    for r in range(n_mem):
        if tracked[r]:
            keep = True
        else:
            keep = False
            age = t_s - mem_t[r]
            for c in range(3):
                hp[k, c] = pay[c] + mem_rel[r, c]
            if 0.0 <= age < hold_s:
                near = False
                for j in range(m):
                    e0, e1, e2 = cur_p[j, 0] - hp[k, 0], cur_p[j, 1] - hp[k, 1], cur_p[j, 2] - hp[k, 2]
                    if e0 * e0 + e1 * e1 + e2 * e2 < merge2:
                        near = True
                        break
                if not near:
                    keep = True
                    hw[k] = 1.0 - age / hold_s
                    k += 1
        if keep:                                 # compacted in order
            if n_keep != r:
                mem_id[n_keep] = mem_id[r]
                mem_t[n_keep] = mem_t[r]
                for c in range(3):
                    mem_rel[n_keep, c] = mem_rel[r, c]
            n_keep += 1
    pts = np.empty((m + k, 3))
    vel = np.empty((m + k, 3))
    w = np.ones(m + k)
    pts[:m] = cur_p
    vel[:m] = cur_v
    for r in range(k):
        pts[m + r] = hp[r]
        vel[m + r] = pay_v
        w[m + r] = hw[r]
    return pts, vel, w, n_keep


def all_additions(on: bool) -> np.ndarray:
    """An ADDITIONS (1,) record with every addition on (`dissipative`) or off (`dissipative_paper`)."""
    return record(ADDITIONS, **{k: bool(on) for k in ADDITION_NAMES})


_WARM = []


def warm_up() -> None:
    """Compile (or load from numba's cache) these kernels once per process, with the argument
    types the controllers pass, when the first controller is built: otherwise the first
    transport step would stall for the compile (seconds on a fresh checkout, while the
    autopilot's offboard stream waits)."""
    if _WARM:
        return
    z3, p0 = np.zeros(3), np.zeros((0, 3))
    dissipative_step(z3, z3, p0, p0, np.ones(0), z3, z3, z3, z3, z3, z3, False, z3, z3, 0.0, 1.0, 0.0, 0.0,
                     0.0, True, record(GAINS, k_yield=1.0),
                     record(PARAMS, mass_kg=1.0, yield_ratio=1.0, max_thrust_n=30.0, gravity_m_s2=9.81),
                     np.zeros(1, STATE), all_additions(True))
    hold_step(np.ones(1, np.int64), np.ones((1, 3)), np.zeros((1, 3)), z3, z3, 0.0, 1.0, 0.36,
              np.zeros(2, np.int64), np.zeros((2, 3)), np.zeros(2), 1)
    saturate(0.0, 0.0, 0.0, 1.0, 30.0, 0.5, 9.81)
    _WARM.append(True)
