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
quasi-static part, magnitude capped at the robot's capability f_max,i). With the pull
compensated the robot would be rigid in altitude, so the node-to-robot rest length l_i(0)
carries a tension admittance: l_i(0) = design + (T_filtered - T_nominal)/k_yield * L/v (a
robot pulled harder than its planned share sinks
and hands load to the others, one pulled less climbs - only while the payload should hang;
T_nominal is capability-weighted, so a weak robot yields first).
x_i is the robot's cable hook and x_{n+1} the payload hook (the paper's attachment points).
Everything beyond the paper's equations is an addition switchable by name
(`mission.controller.additions`, kernels.ADDITION_NAMES; `resolve_additions`): controller type
`dissipative_paper` is this same law with all of them off. All choices are discussed in docs/CONTROL.md. The arithmetic is `kernels.dissipative_step` (the
only implementation of the law); this module prepares its inputs: the payload point the nodes
use (perceived horizontally, the reference altitude), the neighbours (tracked and held).
"""
from __future__ import annotations

import math

import numpy as np

from flightstack.control import kernels as K
from flightstack.control.design import FormationDesign, mapped_rest_design, nearest_spacing_m
from flightstack.control.types import ControlOutput, Observation, ReferenceSample, neighbour_arrays
from mission.schema import Mission

HANG_BLEND_M = 0.3        # payload reference height over its support for full hanging behaviour
NB_MERGE_M = 0.6          # a track this close to a held neighbour is that neighbour

DEFAULT_GAINS = dict(k_ij=10.0, c_ij=6.0, k_i=20.0, c_i=10.0, f_c=4.0, k_track=10.0, c_track=6.0,
                     k_yield=15.0, tension_ff=1.0, tension_ff_z=0.0, tau_hor_s=0.0, neighbour_hold_s=2.0,
                     k_sep=0.0, sep_fraction=0.85, c_sep=0.0, follow_speed_m_s=0.0, k_bearing=0.0, sep_z_weight=0.0,
                     k_radius=0.0, climb_fade_m=0.0, vz_band_m_s=0.0, pull_change_tau_s=0.0,
                     pull_rise_share=1.0, unload_inward_ratio=0.0,
                     unload_inward_vz_m_s=0.0, node_drop_floor_m=0.0, k_payload=0.0, radius_nodes_incl=0.0,
                     node_rate_drop_share=0.0, yield_climb_m_s=0.0, sep_blind_scale=0.0,
                     sep_blind_down_share=0.0, node_rest_map=0.0, node_edge_fade=0.0,
                     cable_anchor_share=0.0)
_ONES: dict[int, np.ndarray] = {}


def _ones(k: int) -> np.ndarray:
    """np.ones(k) for the tracked neighbours' weights, one array per k (the kernel only reads it)."""
    w = _ONES.get(k)
    if w is None:
        w = _ONES[k] = np.ones(k)
    return w
_ZERO3 = np.zeros(3)


def resolve_gains(mission: Mission, robot: int) -> dict:
    """Defaults < mission.controller.gains < robots.list[k].controller (per-robot override)."""
    g = dict(DEFAULT_GAINS)
    for src in (mission.controller.gains, mission.robot(robot).controller):
        for k, v in src.model_dump().items():
            if v is not None and k in g:
                g[k] = float(v)
    return g


def resolve_additions(mission: Mission) -> dict:
    """name -> on, for kernels.ADDITION_NAMES: `dissipative_paper` has none (the paper's law),
    `dissipative` those of `mission.controller.additions` (all on by default)."""
    c = mission.controller
    if c.type == "dissipative_paper":
        return {k: False for k in K.ADDITION_NAMES}
    a = c.additions.model_dump()
    return {k: bool(a[k]) for k in K.ADDITION_NAMES}


def sep_full_m(mission: Mission, robot: int) -> float:
    """The separation damper's full-strength distance from the robot's own nominal airframe:
    `sep_full_envelopes` (per-robot override < mission) x 2 x vehicle_half_width_m; 0 (off: the
    kernel's SEP_ENVELOPE_FRACTION x the design spacing) when unset."""
    share = mission.robot(robot).controller.sep_full_envelopes
    if share is None:
        share = mission.controller.gains.sep_full_envelopes
    return float(share or 0.0) * 2.0 * float(mission.controller.vehicle_half_width_m)


class HangingFactor:
    """beta(payload reference): 0 while the reference payload rests on the ground or a platform,
    rising to 1 at HANG_BLEND_M above it (the `resting_payload` addition; the baselines use the
    same function)."""

    def __init__(self, mission: Mission, half_height_m: float):
        self.hh = half_height_m
        self._start_rest_z = max(mission.payload.start_m[2], half_height_m)
        self._platforms = [(pl.center_xy_m[0], pl.center_xy_m[1], pl.size_m[0] / 2, pl.size_m[1] / 2, pl.top_z_m)
                           for pl in mission.world.platforms]

    def __call__(self, payload_ref_m) -> float:
        x, y, z = np.asarray(payload_ref_m, dtype=float).tolist()
        top = 0.0
        for cx, cy, hx, hy, top_z in self._platforms:
            if abs(x - cx) <= hx and abs(y - cy) <= hy:
                top = max(top, top_z)
        rest = top + self.hh if top > 0.0 else max(self.hh, self._start_rest_z)
        return min(max((z - rest) / HANG_BLEND_M, 0.0), 1.0)


def design_spacing_m(design: FormationDesign) -> float:
    """Nearest-neighbour distance of the designed robot layout (0 for one robot)."""
    return nearest_spacing_m(design.radius_m, design.azimuth_rad)


class DissipativeController:
    """OuterLoop for robot `robot` (1-based) flying `design` (the per-robot plan's formation).

    `gains` (kernels.GAINS), `params` (kernels.PARAMS) and `state` (kernels.STATE) are the
    kernel's records: `gains["k_i"]`, `params["range_m"]`, `state["hold_n"]`; a write to gains
    or params takes effect at the next step."""

    def __init__(self, mission: Mission, robot: int, design: FormationDesign):
        self.mission = mission
        self.robot = robot
        self.i = i = robot - 1
        self.design = d = design
        c = mission.controller
        self.hh = d.half_height_m
        self._gains = K.record(K.GAINS, **resolve_gains(mission, robot))
        self.gains = self._gains[0]
        self._params = K.record(
            K.PARAMS, hook_below_m=d.hook_below_m,
            range_m=mission.robot(robot).perception_range_m or mission.sensors.lidar_range_m,
            member_radius_m=float(np.max(d.cable_length_m)), design_spacing_m=design_spacing_m(d),
            bearing_rad=float(d.azimuth_rad[i]), radius_m=float(d.radius_m[i]),
            l_ij0_m=d.l_ij0_m, l_i00_m=float(d.node_centre_rest_m[i]), l_i0_m=float(d.l_i0_m[i]),
            yield_ratio=float(d.cable_length_m[i] / d.vertical_m[i]), cable_m=float(d.cable_length_m[i]),
            f_max_n=float(d.capability_n[i]),
            mass_kg=float(d.mass_kg[i]), max_thrust_n=c.vehicle_max_thrust_n * mission.robot(robot).thrust_scale,
            tilt_max_rad=math.radians(c.tilt_max_deg), gravity_m_s2=mission.world.gravity_m_s2)
        self.params = self._params[0]
        self.params["sep_full_m"] = sep_full_m(mission, robot)
        self.params["blind_tan"] = max(0.0, -math.tan(math.radians(float(mission.sensors.lidar_fov_deg[0]))))
        share = float(self.gains["node_rate_drop_share"])
        if share > 0:
            self.params["rate_drop_m"] = share * float(d.vertical_m[i])
            self.params["nb_rate_drop_m"] = share * float(np.median(d.vertical_m))
        self._l_i0_design_m = float(d.l_i0_m[i])
        self._additions = K.record(K.ADDITIONS, **resolve_additions(mission))
        self.additions = self._additions[0]
        self._radius_nodes = bool(self.additions["radius_nodes"]) and float(self.gains["radius_nodes_incl"]) > 0
        if (bool(self.additions["mapped_rest_lengths"]) and float(self.gains["node_rest_map"]) > 0
                and not self._radius_nodes):
            k0 = float(self.gains["k_track"] if self.additions["centre_edge_gains"] else self.gains["k_ij"])
            rest, cable, rise, centre = mapped_rest_design(mission, float(self.gains["k_ij"]), k0,
                                                           float(self.params["range_m"]),
                                                           float(self.gains["node_edge_fade"]) > 0)
            self.params["map_rest_m"], self.params["map_cable_m"], self.params["map_rise_m"] = rest, cable, rise
            self.params["l_i00_m"] = float(centre[i])
        if self._radius_nodes:
            self._set_radius_geometry(float(d.cable_length_m[i]))
        self.state = np.zeros(1, K.STATE)
        # neighbour_hold's memory (kernels.hold_step): track ids in the order first remembered, their
        # last positions relative to the payload point and when they were last tracked; rows 0..n-1
        self._nb_id, self._nb_rel, self._nb_t = np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0)
        self._nb_n = 0
        self._beta = HangingFactor(mission, self.hh)
        self._t_nom = d.nominal_tension_schedule(i)
        self.rest_slack_m = float(c.takeoff_slack_m)   # the agent's takeoff slack (see compute)
        lead = c.takeoff.liftoff_lead_m
        self.liftoff_lead_m = None if lead is None else float(lead)
        self._lifted = False             # liftoff_lead_m: the payload has come within the lead of its reference
        self._lead_now_m = None          # liftoff_lead_m: the lead held (at least the lag at the take-over)
        self._resume_keep = None         # resume: the slow integrals when the hold began
        self._hold_keep = None           # hold_begins: the same, kept when the own state went stale
        K.warm_up()

    @property
    def mass_kg(self) -> float:
        return float(self.params["mass_kg"])

    @property
    def f_max_n(self) -> float:
        return float(self.params["f_max_n"])

    def hanging_factor(self, payload_ref_m) -> float:
        """HangingFactor: 0 when the reference payload rests on the ground or a platform, rising
        to 1 at HANG_BLEND_M above it."""
        return self._beta(payload_ref_m)

    def reset(self) -> None:
        """Forget the filter and integral state (call when the law takes over the robot)."""
        self.state[0] = np.zeros((), K.STATE)
        self._nb_n = 0
        self._lifted = False
        self._lead_now_m = None

    def set_cable_lift(self, lift_m: float) -> None:
        """The robot flown lift_m above its designed altitude: the node-robot rest length shortened
        by lift_m x yield_ratio (the admittance's own path: yield_m = -lift_m), own cable measured.
        With `radius_nodes` the lift is read back as the own cable's length (the agent's
        own_cable_slot measured it: lift = its drop on the design radius - the design drop) and
        the own node's geometry is set from it (`_set_radius_geometry`)."""
        if self._radius_nodes:
            i, d = self.i, self.design
            r, v = float(d.radius_m[i]), float(d.vertical_m[i])
            self._set_radius_geometry(math.hypot(max(v + float(lift_m), 0.0), r))
            return
        self.params["l_i0_m"] = self._l_i0_design_m - float(lift_m) * float(self.params["yield_ratio"])

    def _set_radius_geometry(self, cable_m: float) -> None:
        """`radius_nodes` (gain radius_nodes_incl = c): this robot's hook is to fly at radius
        r = min(design radius, c x cable_m) from the payload hook (its own cable estimate; c caps
        the inclination, r / L, so a short cable is not held flat), at that cable's taut drop
        v = sqrt(cable_m^2 - r^2) above the payload hook. The nodes are built at fixed drops
        (kernels.radius_node): a neighbour's with the nominal design drop (a neighbour on the design
        radius lands on the design node ring, whatever its height), this robot's own with the drop
        that puts its hook at r on the same ring; the node-robot rest length is the distance from
        that node to the hook at (r, v), and a metre of yield (sinking at that radius) lengthens it
        by (node layer - v) / rest length."""
        i, d, p = self.i, self.design, self.params
        rise = d.node_offset_m - d.half_height_m                  # node layer above the payload hook
        ring = float(d.node_centre_rest_m[i])                     # the node ring the centre edge rests this node on
        p["node_drop_m"] = float(np.median(d.radius_m)) * rise / float(d.l_i00_m)
        r = min(float(d.radius_m[i]), float(self.gains["radius_nodes_incl"]) * cable_m)
        v = min(math.sqrt(max(cable_m * cable_m - r * r, 0.0)), rise - K.MIN_DROP_M)
        v = max(v, K.MIN_DROP_M)
        p["own_node_drop_m"] = r * rise / ring
        l0 = math.hypot(ring - r, rise - v)
        p["l_i0_m"] = l0
        p["yield_len_ratio"] = (rise - v) / l0
        self.radius_cable_m = float(cable_m)

    def warm_start(self, obs: Observation, ref: ReferenceSample, wind_accel_m_s2) -> float:
        """Take over a flying robot whose cable is loaded (the hand-over from SlotTakeoff) without
        a jump: reset, then start the integrals where the robot already is. The load-share
        integral is set so that the node-robot rest length equals the robot's present distance to
        its node (the spring starts slack-free and force-free, so the robot neither sinks nor
        climbs onto another cable's share); the horizontal integral starts from the take-off's
        wind feed-forward `wind_accel_m_s2` (2,) times the effective mass (PX4's velocity
        integrator is not used under acceleration setpoints). Both then run as usual.
        With `controller.takeoff.warm_rest_length` the rest length is matched through the cable
        lift instead (`set_cable_lift`, any size; the admittance starts at zero yield): the
        integral alone is capped at the admittance's range, and a robot on a short cable hangs
        further below its nominal slot than that (the virtual node, extended from a small drop,
        lies metres out: seeds 3, 4 of the faults slice, l_i 4.6-6.0 m against 3.2 m, 20-25 N up).
        Returns the cable lift (m) the robot now flies (0.0 unless warm_rest_length set one)."""
        self.reset()
        if not obs.attached or obs.cable_force_n is None or not np.all(np.isfinite(obs.cable_force_n)):
            return 0.0
        probe = np.zeros(1, K.STATE)
        terms = self._step(obs, ref, probe)
        self._nb_n = 0
        st, p, g, ad = self.state[0], self.params, self.gains, self.additions
        lift = 0.0
        if ad["load_share_integral"] and terms["beta"] >= 1.0 and self.mission.controller.takeoff.warm_rest_length:
            lift = (self._l_i0_design_m - terms["l_i"]) / float(p["yield_ratio"])
            self.set_cable_lift(lift)
            st["yield_i_m"] = -terms["yield_p_m"]
        elif ad["load_share_integral"] and terms["beta"] >= 1.0:
            st["yield_i_m"] = self._matched_yield_i_m(terms)
        share = float(self.mission.controller.takeoff.warm_hold_share)
        if ad["vertical_hold"] and share > 0:
            # the autopilot held the cable's vertical pull in its velocity integrator (its hover
            # thrust learns slowly), which acceleration setpoints do not use: the hold takes it over
            pull = max(0.0, -float(obs.cable_force_n[2])) * terms["m_eff"] / self.mass_kg
            st["hold_n"] = min(share * pull, float(p["f_max_n"]))
        w = np.asarray(wind_accel_m_s2, dtype=float)[:2]
        if ad["horizontal_integral"] and float(g["tau_hor_s"]) > 0 and np.all(np.isfinite(w)):
            hor = w * terms["m_eff"]
            cap = K.HOR_HOLD_SHARE * float(p["f_max_n"])
            norm = float(np.linalg.norm(hor))
            st["hold_hor_n"] = hor * (cap / norm) if norm > cap else hor
        return lift

    def _matched_yield_i_m(self, terms) -> float:
        """The load-share integral that makes the node-robot rest length equal the present
        distance l_i of `terms` (a step on a fresh state): the spring starts force-free."""
        p = self.params
        ratio = float(p["yield_len_ratio"] if self._radius_nodes else p["yield_ratio"])   # the kernel's
        want = (terms["l_i"] - float(p["l_i0_m"])) / ratio
        want = min(max(want, -K.MAX_YIELD_M * K.CLIMB_SHARE), K.MAX_YIELD_M)
        return want - terms["yield_p_m"]

    def _slow_integrals(self) -> tuple:
        st = self.state[0]
        return float(st["hold_n"]), st["hold_hor_n"].copy(), st["centre_m"].copy(), st["payload_err_m"].copy()

    def hold_begins(self) -> None:
        """The own state has gone stale (the link may be lost; a hold may follow): keep the slow
        integrals as they are now for `resume` (the law runs on a predicted own state until then)."""
        self._hold_keep = self._slow_integrals()

    def hold_cancel(self) -> None:
        """The own state is back before the autopilot can have left OFFBOARD: no hold."""
        self._hold_keep = None

    def resume(self, obs: Observation, ref: ReferenceSample, first: bool) -> None:
        """Take the robot back after an autopilot hold (`controller.offboard_reentry_warm`; the agent
        calls this before each step until OFFBOARD is accepted, `first` at the first one): the slow
        integrals of loads that outlast a hold (vertical hold, wind, centre shift, payload error) as
        they were when the own state went stale (`hold_begins`; else at `first`), everything else from the own present state, as `warm_start`
        does: filters and clock re-seeded, the load-share integral matched to the present node-robot
        distance (the robot sank or climbed while it held: the spring starts force-free instead of
        throwing it back onto its old slot). The lift-off latch and the cable lift stay."""
        if first or self._resume_keep is None:
            self._resume_keep = self._hold_keep if self._hold_keep is not None else self._slow_integrals()
            self._hold_keep = None
        hold, hor, centre, perr = self._resume_keep
        self.state[0] = np.zeros((), K.STATE)
        self._nb_n = 0
        st = self.state[0]
        st["hold_n"], st["hold_hor_n"], st["centre_m"], st["payload_err_m"] = hold, hor, centre, perr
        if not obs.attached or obs.cable_force_n is None or not np.all(np.isfinite(obs.cable_force_n)):
            return
        probe = self.state.copy()
        terms = self._step(obs, ref, probe)
        self._nb_n = 0
        if self.additions["load_share_integral"] and terms["beta"] >= 1.0:
            st["yield_i_m"] = self._matched_yield_i_m(terms)

    def held_track_ids(self) -> list[int]:
        """The track ids `neighbour_hold` remembers (tracked at the last step or held), oldest first."""
        return self._nb_id[:self._nb_n].tolist()

    def _neighbour_points(self, obs: Observation, pay: np.ndarray, pay_v: np.ndarray):
        """Positions, velocities and weights (M,) of the neighbours the node springs use: the
        tracked ones (weight 1) and, for `neighbour_hold_s`, those whose track was just lost,
        held at their last position relative to the perceived payload with a weight fading to
        0. The LiDAR's vertical FOV (-7 deg) loses a neighbour 0.17 m lower at 1.4 m, or
        behind a 10 deg wind tilt; with the uniform (pre-stressed) rest length every such flicker
        was a 3-5 N kick sideways (CONTROL.md, "Faults"). A held neighbour is dropped once a
        track is within NB_MERGE_M of it (the tracker re-acquired it under a new id). The
        memory's bookkeeping is `kernels.hold_step`."""
        hold_s = float(self._gains["neighbour_hold_s"][0]) if self._additions["neighbour_hold"][0] else 0.0
        cur_id, cur_p, cur_v = neighbour_arrays(obs.neighbours)
        m = len(cur_id)
        if hold_s <= 0:
            return cur_p, cur_v, _ones(m)
        need = self._nb_n + m
        if need > len(self._nb_id):
            cap = max(need, 2 * len(self._nb_id), 16)
            n = self._nb_n
            ids, rel, ts = np.zeros(cap, np.int64), np.zeros((cap, 3)), np.zeros(cap)
            ids[:n], rel[:n], ts[:n] = self._nb_id[:n], self._nb_rel[:n], self._nb_t[:n]
            self._nb_id, self._nb_rel, self._nb_t = ids, rel, ts
        pts, vel, w, self._nb_n = K.hold_step(cur_id, cur_p, cur_v, pay, pay_v, float(obs.t_s), hold_s, NB_MERGE_M ** 2,
                                              self._nb_id, self._nb_rel, self._nb_t, self._nb_n)
        return pts, vel, w

    def _step(self, obs: Observation, ref: ReferenceSample, state: np.ndarray) -> K.OutputTerms:
        """One step of the law (kernels.dissipative_step) for this robot on `state` (a STATE (1,) record).

        beta (hanging_factor): 0 while the reference has the payload resting on a support,
        1 once it should hang: a resting payload is not a pendulum, and building q_i through it
        lets a taut robot drag it along the ground. While resting the design layout is flown
        `rest_slack_m` lower (the agent's takeoff slack), so the take-off pose is already an
        equilibrium of the node springs; the drop fades out with beta during lift-off. The
        nodes use the perceived payload's horizontal position (blended in with beta) but the
        reference altitude and velocity (CONTROL.md, "Virtual nodes at the reference altitude")."""
        ad = self.additions
        pay_ref_m = np.asarray(ref.payload_ref_m, dtype=float)
        q0v = np.asarray(ref.q0_vel_m_s, dtype=float)
        beta = self.hanging_factor(pay_ref_m) if ad["resting_payload"] else 1.0
        r0, r1, r2 = pay_ref_m.tolist()
        v0, v1, v2 = q0v.tolist()
        slack = self.rest_slack_m
        drop = slack * (1.0 - beta)
        ddrop = -slack * v2 / HANG_BLEND_M if 0.0 < beta < 1.0 else 0.0
        pay_obs = obs.payload_position_m
        seen = pay_obs is not None
        pay_obs = np.asarray(pay_obs, dtype=float) if seen else _ZERO3
        if seen and beta > 0.0:
            o0, o1, o2 = pay_obs.tolist()
            pz = r2 + self.hh - drop if ad["reference_altitude_nodes"] else o2 + self.hh
            pay = np.array((beta * o0 + (1 - beta) * r0, beta * o1 + (1 - beta) * r1, pz))
        else:
            pay = np.array((r0, r1, r2 + self.hh - drop))
        pv = obs.payload_velocity_m_s
        if ad["reference_payload_velocity"] or pv is None or not seen:
            pay_v = np.array((v0, v1, v2 - ddrop))
        else:
            pv0, pv1, pv2 = np.asarray(pv, dtype=float).tolist()
            pay_v = np.array((pv0, pv1, v2 - ddrop if ad["reference_altitude_nodes"] else pv2))
        nb_p, nb_v, nb_w = self._neighbour_points(obs, pay, pay_v)
        attached = bool(obs.attached)
        f = obs.cable_force_n
        f_hat = _ZERO3 if (f is None or not attached) else np.asarray(f, dtype=float)
        t_s = float(obs.t_s)
        t_nom = self.nominal_tension_n(t_s) if attached else 0.0
        return K.OutputTerms(K.dissipative_step(np.asarray(obs.position_m, dtype=float), np.asarray(obs.velocity_m_s, dtype=float),
                                 nb_p, nb_v, nb_w, pay, pay_v, np.asarray(ref.q0_m, dtype=float), q0v,
                                 np.asarray(ref.q0_acc_m_s2, dtype=float), pay_ref_m, seen, pay_obs, f_hat, t_s,
                                 beta, drop, ddrop, t_nom, attached, self._gains, self._params, state,
                                 self._additions))

    def liftoff_reference(self, obs: Observation, ref: ReferenceSample) -> ReferenceSample:
        """`controller.takeoff.liftoff_lead_m`: until the perceived payload first comes within the
        lead of its reference (latched; reset() re-arms it), the vertical reference the law flies is
        held at most max(lead, the payload's lag behind its reference at the first step after the
        take-over) above the perceived payload (no step at the take-over; from there the node layer
        rises only with the payload's own progress), its vertical velocity between 0 and the
        payload's perceived climb rate (never above the reference's) and its vertical acceleration 0.
        Why: at the hand-over the payload still rests while its reference is ~0.5 m up, and the
        node layer, the centre edge and the payload-altitude anchor of the load-share integral all
        pull towards the reference: the payload is snatched up and overshoots (docs/CONTROL.md,
        "Lift-off under the law"). Horizontal components are unchanged; with the payload unseen the
        reference is used as planned."""
        lead = self.liftoff_lead_m
        if lead is None or self._lifted or obs.payload_position_m is None:
            return ref
        pay_z = float(obs.payload_position_m[2])
        ref_z = float(ref.payload_ref_m[2])
        if pay_z >= ref_z - lead:
            self._lifted = True
            return ref
        if self._lead_now_m is None:
            self._lead_now_m = max(lead, ref_z - pay_z)
        shift = ref_z - (pay_z + self._lead_now_m)
        if shift <= 0.0:
            return ref
        pv = obs.payload_velocity_m_s
        vz_ref = float(ref.q0_vel_m_s[2])
        vz = min(max(float(pv[2]), 0.0), max(vz_ref, 0.0)) if pv is not None else 0.0
        q0 = np.array(ref.q0_m, dtype=float)
        q0[2] -= shift
        q0v = np.array(ref.q0_vel_m_s, dtype=float)
        q0v[2] = vz
        q0a = np.array(ref.q0_acc_m_s2, dtype=float)
        q0a[2] = 0.0
        pay_ref = np.array(ref.payload_ref_m, dtype=float)
        pay_ref[2] -= shift
        return ReferenceSample(t_s=ref.t_s, q0_m=q0, q0_vel_m_s=q0v, q0_acc_m_s2=q0a, payload_ref_m=pay_ref)

    def compute(self, obs: Observation, ref: ReferenceSample) -> ControlOutput:
        """One step of the law (`_step`) on this robot's state, on the lift-off reference
        (`liftoff_reference`, the planned one unless `controller.takeoff.liftoff_lead_m`)."""
        if self.liftoff_lead_m is not None:
            ref = self.liftoff_reference(obs, ref)
        terms = self._step(obs, ref, self.state)
        return ControlOutput(acceleration_m_s2=terms["acceleration_m_s2"], virtual_node_m=terms["virtual_node_m"],
                             terms=terms)

    def nominal_tension_n(self, t_s: float) -> float:
        """design.nominal_tension_n(i, t_s) from its schedule (it changes only at planned events)."""
        value = self._t_nom[0]
        for t_k, v_k in self._t_nom[1]:
            if t_k > t_s:
                break
            value = v_k
        return value
