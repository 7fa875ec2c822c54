"""The two baselines of the paper's Fig. 5 benchmark, as outer loops with the dissipative loop's
contract (`compute(obs, ref) -> ControlOutput`, same Observation, no communication, no truth).

Both fly the same designed formation as the dissipative loop (`design.formation_design`: each
robot's design bearing, horizontal radius and cable geometry from the mission), so the three
methods differ only in their control law. Offsets are of robot centres (PX4 positions):

    o_i = (r_i cos az_i, r_i sin az_i, h_pay/2 + v_i + hook_i)   relative to the payload centre
    d_i = o_i - node_offset e_z                                  relative to q_0 (node layer)

Formation-based (passivity-style formation keeping with a suspended load, as the paper cites):

    a_i = a_0 + k_c sum_j [(x_j - x_i) - (d_s(j) - d_i)] + c_c sum_j (v_j - v_i)
              + k_t (q_0 + d_i - x_i) + c_t (dq_0 - v_i) - f_i / m_i

  j runs over perceived neighbours; s(j) is the formation slot of neighbour j, found by a
  one-to-one assignment (Hungarian, scipy) of the neighbours' predicted offsets d_i + (x_j - x_i)
  to the other robots' slots (robots have no identity), gated at `slot_gate_m`.

Payload leader (the payload is the leader; every robot holds its slot around the perceived
payload and the slots are shifted by the payload's tracking error):

    x_des = p_hat + o_i + (1 + k_e)(p_ref - p_hat) = p_ref + o_i + k_e (p_ref - p_hat)
    v_des = v_ref + k_e (v_ref - v_hat)
    a_i   = a_ref + k_p (x_des - x_i) + k_d (v_des - v_i) - f_i / m_i

f_i is the perceived cable force on the robot (load cell + swivel), low-passed (tau `ff_tau_s`: the
cable is stiff and the autopilot lags, so the raw force fed back through the lag would undo the
cable's passive stiffness at high frequency) and its horizontal part fed forward in full (the
vertical part is learned by the autopilot's hover thrust estimator, PX4 MPC_USE_HTE=1; the
dissipative loop caps its feed-forward at the robot's capability; a baseline has no such notion).
Every setpoint goes through the same thrust/tilt saturation as the dissipative loop
(`kernels.saturate`); the formation baseline's neighbour arithmetic is compiled
(`formation_kernels.py`).

The engineering the dissipative law got, where it applies (mission `controller.additions`, same
names, all on by default; docs/BASELINES.md "Engineering"): `effective_mass` (the feedback as a
force m_i a_fb and the feed-forward divided by m_eff = m_i + unfed vertical cable share / g, the
saturation with m_eff), `resting_payload` (while the reference payload rests: the slots flown
`takeoff_slack_m` lower, fading out with beta during lift-off, no feed-forward, the payload
leader's correction from the reference payload), `centre_integral` (the slots shifted by the
same slow integral of the perceived payload's horizontal error as the dissipative law's centre),
`tension_feedforward` (the cable feed-forward the baselines always had). With the first three
off a baseline is exactly the one before this engineering (golden test).
Equations, gains and how they were tuned: docs/BASELINES.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from flightstack.control import formation_kernels as FK
from flightstack.control import kernels as K
from flightstack.control.design import FormationDesign
from flightstack.control.dissipative import HANG_BLEND_M, HangingFactor, design_spacing_m, resolve_gains, sep_full_m
from flightstack.control.types import ControlOutput, Observation, ReferenceSample
from mission.schema import Mission


BASELINE_ADDITIONS = ("effective_mass", "resting_payload", "centre_integral", "tension_feedforward")


@dataclass(frozen=True)
class FormationGains:
    """Accelerations per metre (1/s^2) and per m/s (1/s). Chosen by tools in docs/BASELINES.md."""
    k_c: float = 0.5          # consensus stiffness per perceived neighbour
    c_c: float = 0.25         # consensus damping per perceived neighbour
    k_t: float = 8.0          # tracking stiffness to the own slot around q_0
    c_t: float = 3.96         # damping against the reference velocity (zeta 0.7)
    tension_ff: float = 1.0   # share of the perceived cable force fed forward
    ff_tau_s: float = 0.3     # low-pass of that force (the cable is stiff, the autopilot lags)
    ff_vertical: float = 0.0  # share of its vertical part (the autopilot's HTE learns that part)
    slot_gate_m: float = 1.5  # a neighbour further than this from every free slot is ignored
    sep_share: float = 0.0    # share of the dissipative law's separation barrier flown (0: off)
    follow_speed_m_s: float = 0.0  # a neighbour this far off the reference velocity fades out of the consensus (0: off)


@dataclass(frozen=True)
class LeaderGains:
    k_p: float = 2.0          # position gain to the desired slot (1/s^2)
    k_d: float = 2.5          # velocity gain (1/s)
    k_e: float = 0.5          # slot shift per metre of payload tracking error
    tension_ff: float = 1.0
    ff_tau_s: float = 0.3
    ff_vertical: float = 0.0


def _mission_gains(section) -> dict:
    """The gains a mission sets (`controller.formation_gains` / `controller.leader_gains`, None = default);
    precedence: the dataclass defaults < the mission < constructor overrides."""
    return {k: float(v) for k, v in section.model_dump().items() if v is not None}


def slot_offsets(design: FormationDesign) -> np.ndarray:
    """(N, 3) designed robot-centre offsets o_i from the payload centre."""
    r, az = design.radius_m, design.azimuth_rad
    z = design.half_height_m + design.vertical_m + design.hook_below_m
    return np.stack([r * np.cos(az), r * np.sin(az), z], axis=1)


def assign_slots(i: int, offsets: np.ndarray, rel_m: np.ndarray, gate_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Slot index for each perceived neighbour (rel_m: (k, 3) neighbour minus own position), or -1.

    The neighbour's predicted offset is o_i + rel; neighbours and the other slots are matched
    one-to-one minimising the summed distance; a match further than `gate_m` is rejected.
    Returns (slots (k,), distance to the matched slot (k,), inf if unmatched)."""
    rel_m = np.asarray(rel_m, dtype=float).reshape(-1, 3)
    if len(rel_m) == 0 or len(offsets) < 2:
        return np.full(len(rel_m), -1, dtype=np.int64), np.full(len(rel_m), np.inf)
    cost, others = FK.slot_costs(offsets, i, rel_m)
    return _match(cost, others, gate_m)


def _match(cost: np.ndarray, others: np.ndarray, gate_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The one-to-one assignment (Hungarian, scipy) of the cost matrix, gated (assign_slots)."""
    rows, cols = linear_sum_assignment(cost)
    return FK.gated_slots(rows, cols, cost, others, float(gate_m))


class _Baseline:
    """Shared set-up: designed formation, mass, capability limits, saturation."""

    def __init__(self, mission: Mission, robot: int, design: FormationDesign):
        self.mission = mission
        self.robot = robot
        self.i = robot - 1
        self.design = d = design
        c = mission.controller
        self.offsets = slot_offsets(d)
        self.node_offset_m = float(d.node_offset_m)
        self.mass_kg = float(d.mass_kg[self.i])
        self.max_thrust_n = c.vehicle_max_thrust_n * mission.robot(robot).thrust_scale
        self.tilt_max_rad = math.radians(c.tilt_max_deg)
        self.g = mission.world.gravity_m_s2
        self.range_m = mission.robot(robot).perception_range_m or mission.sensors.lidar_range_m
        self._f_filt = None          # low-passed cable force (3 floats)
        self._f_t = None
        a = mission.controller.additions.model_dump()
        self.additions = {k: bool(a[k]) for k in BASELINE_ADDITIONS}
        self.rest_slack_m = float(c.takeoff_slack_m)
        self._beta = HangingFactor(mission, d.half_height_m)
        self._centre = [0.0, 0.0]    # payload-error integral (m), the slots' horizontal shift
        self._t_last = None
        self.cable_lift_m = 0.0      # own_cable_slot: the slot's vertical shift for the own cable
        self._centre_keep = None     # resume: the payload-error integral when the hold began
        self._hold_keep = None       # hold_begins: the same, kept when the own state went stale
        K.warm_up()
        FK.warm_up()

    def reset(self) -> None:
        """Forget the payload-error integral (the agent calls this when an outer loop takes over
        the robot); the cable-force low-pass stays valid across phases."""
        self._centre = [0.0, 0.0]
        self._t_last = None

    def warm_start(self, obs: Observation, ref: ReferenceSample, wind_accel_m_s2) -> float:
        """As reset: the baselines integrate nothing that the hand-over could start warm (cable lift 0.0)."""
        self.reset()
        return 0.0

    def hold_begins(self) -> None:
        """The own state has gone stale: keep the payload-error integral for `resume`."""
        self._hold_keep = list(self._centre)

    def hold_cancel(self) -> None:
        """The own state is back before the autopilot can have left OFFBOARD: no hold."""
        self._hold_keep = None

    def resume(self, obs: Observation, ref: ReferenceSample, first: bool) -> None:
        """Take the robot back after an autopilot hold (`controller.offboard_reentry_warm`, before
        each step until OFFBOARD is accepted): the payload-error integral as it was when the own
        state went stale (`hold_begins`; else at `first`), the clock re-seeded."""
        if first or self._centre_keep is None:
            self._centre_keep = self._hold_keep if self._hold_keep is not None else list(self._centre)
            self._hold_keep = None
        self._centre = list(self._centre_keep)
        self._t_last = None

    def set_cable_lift(self, lift_m: float) -> None:
        """The own slot flown lift_m above its designed altitude (the own cable's, measured)."""
        self.cable_lift_m = float(lift_m)

    def _prelude(self, obs: Observation, ref: ReferenceSample) -> tuple:
        """(beta, slot drop (m), its rate (m/s)) of `resting_payload`, and one step of the
        `centre_integral` (kernels.CENTRE_TAU_S, +-CENTRE_MAX_M, only while the payload should
        hang and is perceived), as the dissipative law does them."""
        ad = self.additions
        p_ref = np.asarray(ref.payload_ref_m, dtype=float).tolist()
        beta = self._beta(p_ref) if ad["resting_payload"] else 1.0
        drop = self.rest_slack_m * (1.0 - beta)
        ddrop = -self.rest_slack_m * float(ref.q0_vel_m_s[2]) / HANG_BLEND_M if 0.0 < beta < 1.0 else 0.0
        t = float(obs.t_s)
        dt = min(0.1, max(0.0, t - self._t_last)) if self._t_last is not None else 0.0
        self._t_last = t
        if ad["centre_integral"] and beta >= 1.0 and obs.payload_position_m is not None and dt > 0:
            ph = np.asarray(obs.payload_position_m, dtype=float).tolist()
            for k in range(2):
                cn = self._centre[k] + (ph[k] - p_ref[k]) * dt / K.CENTRE_TAU_S
                self._centre[k] = min(max(cn, -K.CENTRE_MAX_M), K.CENTRE_MAX_M)
        return beta, drop, ddrop

    def _cable_ff(self, obs: Observation, share: float, tau_s: float, vertical: float, beta: float = 1.0) -> tuple:
        """(-share * beta * low-passed perceived cable force / m_eff (zero while detached or
        unknown, or with `tension_feedforward` off), m_eff): its vertical part scaled by
        `vertical` (PX4's hover thrust estimator already learns the steady vertical load as hover
        thrust: feeding it forward too would count it twice); m_eff = m_i (+ the unfed vertical
        share / g with `effective_mass`). Plain floats (3-vectors: numpy's per-call overhead was
        most of the cost)."""
        if obs.cable_force_n is None or not obs.attached:
            f = (0.0, 0.0, 0.0)
        else:
            f = tuple(np.asarray(obs.cable_force_n, dtype=float).tolist())
        if self._f_filt is None:
            self._f_filt = f
        elif self._f_t is not None and obs.t_s > self._f_t:
            a = min(1.0, (obs.t_s - self._f_t) / max(tau_s, 1e-6))
            self._f_filt = tuple(fk + a * (ok - fk) for fk, ok in zip(self._f_filt, f))
        self._f_t = obs.t_s
        f0, f1, f2 = self._f_filt
        ad = self.additions
        if not ad["tension_feedforward"]:
            share, vertical = 0.0, 0.0
        m = self.mass_kg
        if ad["effective_mass"]:
            m = m + (1.0 - vertical) * max(0.0, -f2) / self.g
        if beta != 1.0:
            share = share * beta
        return (-share * f0 / m, -share * f1 / m, -share * f2 * vertical / m), m

    def _combine(self, a_ref, feedback: tuple, ff, m_eff: float) -> list:
        """a_ref + the feedback terms (3-vectors) + ff, per axis in that order; with
        `effective_mass` the feedback acts as the force m_i a_fb on the heavier robot the
        autopilot flies (a_fb m_i / m_eff), as the dissipative law's F / m_eff."""
        out = []
        s = self.mass_kg / m_eff if self.additions["effective_mass"] else None
        for k in range(3):
            if s is None:
                a = a_ref[k]
                for t in feedback:
                    a += t[k]
            else:
                b = 0.0
                for t in feedback:
                    b += t[k]
                a = a_ref[k] + s * b
            out.append(a + ff[k])
        return out

    def _output(self, a_raw, terms: dict, m_eff: float | None = None) -> ControlOutput:
        """Saturated setpoint (kernels.saturate, with m_eff if given) and the terms."""
        m = self.mass_kg if m_eff is None else m_eff
        ax, ay, az, sat = K.saturate(a_raw[0], a_raw[1], a_raw[2], m, self.max_thrust_n,
                                     self.tilt_max_rad, self.g)
        terms.update(saturated=sat, a_unsaturated=np.array(a_raw), m_eff=m, centre_shift_m=np.array(self._centre))
        return ControlOutput(acceleration_m_s2=np.array((ax, ay, az)), virtual_node_m=None, terms=terms)


class FormationController(_Baseline):
    """Formation-based baseline: pre-designed formation held by relative-position feedback."""

    def __init__(self, mission: Mission, robot: int, design: FormationDesign,
                 gains: FormationGains | None = None, **overrides):
        super().__init__(mission, robot, design)
        self.gains = replace(gains or FormationGains(), **{**_mission_gains(mission.controller.formation_gains), **overrides})
        self.d = self.offsets - np.array([0.0, 0.0, self.node_offset_m])     # offsets from q_0
        self._d_i = self.d[self.i].tolist()
        self._sep = None         # (k_sep, c_sep, d_sep, d_full, z weight) of the barrier, sep_share applied
        if self.gains.sep_share > 0:
            dg = resolve_gains(mission, robot)
            spacing = design_spacing_m(design)
            d_full = sep_full_m(mission, robot) or K.SEP_ENVELOPE_FRACTION * spacing
            self._sep = (self.gains.sep_share * dg["k_sep"], self.gains.sep_share * dg["c_sep"],
                         dg["sep_fraction"] * spacing, d_full, dg["sep_z_weight"])

    def compute(self, obs: Observation, ref: ReferenceSample) -> ControlOutput:
        g = self.gains
        beta, drop, ddrop = self._prelude(obs, ref)
        x = np.asarray(obs.position_m, dtype=float)
        v = np.asarray(obs.velocity_m_s, dtype=float)
        consensus = consensus_damp = (0.0, 0.0, 0.0)
        used = 0
        if obs.neighbours:
            xj = np.array([n.position_m for n in obs.neighbours], dtype=float).reshape(-1, 3)
            keep, rel, cost, others = FK.candidates(xj, x, float(self.range_m), self.d, self.i)
            if len(keep) and len(others):
                slots, _ = _match(cost, others, g.slot_gate_m)
                vj = np.array([n.velocity_m_s for n in obs.neighbours], dtype=float).reshape(-1, 3)
                w = np.ones(len(keep))
                if g.follow_speed_m_s > 0:
                    # a neighbour that does not follow the reference (an autopilot in HOLD) is let
                    # go by the consensus, faded out between 1x and 2x follow_speed (the law's follow_filter)
                    dq = np.asarray(ref.q0_vel_m_s, dtype=float)
                    lag = np.hypot(vj[keep, 0] - dq[0], vj[keep, 1] - dq[1]) / g.follow_speed_m_s
                    w = np.clip(2.0 - lag, 0.0, 1.0)
                cons, damp, used = FK.consensus(rel, vj, keep, v, slots, self.d, self.i, g.k_c, g.c_c, w)
                if used:
                    consensus, consensus_damp = tuple(cons.tolist()), tuple(damp.tolist())
        sep = (0.0, 0.0, 0.0)
        if self._sep is not None and obs.neighbours:
            k_sep, c_sep, d_sep, d_full, wz = self._sep
            xj = np.array([n.position_m for n in obs.neighbours], dtype=float).reshape(-1, 3)
            vj = np.array([n.velocity_m_s for n in obs.neighbours], dtype=float).reshape(-1, 3)
            f = np.zeros(3)
            K.separation_force(x, v, xj, vj, np.ones(len(xj)), k_sep, c_sep, d_sep, d_full, wz, f)
            sep = tuple((f / self.mass_kg).tolist())
        slot = [q + dk for q, dk in zip(np.asarray(ref.q0_m, dtype=float).tolist(), self._d_i)]
        dq0 = np.asarray(ref.q0_vel_m_s, dtype=float).tolist()
        if self.additions["centre_integral"] or self.additions["resting_payload"]:
            slot = [slot[0] - self._centre[0], slot[1] - self._centre[1], slot[2] - drop]
            dq0 = [dq0[0], dq0[1], dq0[2] - ddrop]
        if self.cable_lift_m:
            slot[2] += self.cable_lift_m
        xs, vs = x.tolist(), v.tolist()
        track = [g.k_t * (sk - xk) for sk, xk in zip(slot, xs)]
        damp = [g.c_t * (dk - vk) for dk, vk in zip(dq0, vs)]
        ff, m_eff = self._cable_ff(obs, g.tension_ff, g.ff_tau_s, g.ff_vertical, beta)
        a = self._combine(np.asarray(ref.q0_acc_m_s2, dtype=float).tolist(),
                          (consensus, consensus_damp, track, damp) + ((sep,) if self._sep is not None else ()), ff, m_eff)
        terms = dict(consensus=np.array(consensus), consensus_damping=np.array(consensus_damp),
                     tracking=np.array(track), damping=np.array(damp), tension_ff=np.array(ff),
                     neighbours_used=used, slot_m=np.array(slot), beta=beta)
        if self._sep is not None:
            terms["separation"] = np.array(sep)
        return self._output(a, terms, m_eff)


class PayloadLeaderController(_Baseline):
    """Payload-leader baseline: each robot tracks its slot around the perceived payload, shifted
    by the payload's tracking error; PD + reference acceleration feed-forward."""

    def __init__(self, mission: Mission, robot: int, design: FormationDesign,
                 gains: LeaderGains | None = None, **overrides):
        super().__init__(mission, robot, design)
        self.gains = replace(gains or LeaderGains(), **{**_mission_gains(mission.controller.leader_gains), **overrides})
        self._o_i = self.offsets[self.i].tolist()

    def compute(self, obs: Observation, ref: ReferenceSample) -> ControlOutput:
        g = self.gains
        beta, drop, ddrop = self._prelude(obs, ref)
        x = np.asarray(obs.position_m, dtype=float).tolist()
        v = np.asarray(obs.velocity_m_s, dtype=float).tolist()
        p_ref = np.asarray(ref.payload_ref_m, dtype=float).tolist()
        v_ref = np.asarray(ref.q0_vel_m_s, dtype=float).tolist()   # payload ref = q_0 - node offset: same rates
        if obs.payload_position_m is not None:
            p_hat = np.asarray(obs.payload_position_m, dtype=float).tolist()
            v_hat = (v_ref if obs.payload_velocity_m_s is None
                     else np.asarray(obs.payload_velocity_m_s, dtype=float).tolist())
        else:       # payload not perceived this cycle: no correction
            p_hat, v_hat = p_ref, v_ref
        if beta < 1.0:   # resting: the correction fades in from the reference payload with beta
            p_hat = [beta * ph + (1.0 - beta) * pr for ph, pr in zip(p_hat, p_ref)]
            v_hat = [beta * vh + (1.0 - beta) * vr for vh, vr in zip(v_hat, v_ref)]
        x_des = [pr + o + g.k_e * (pr - ph) for pr, o, ph in zip(p_ref, self._o_i, p_hat)]
        v_des = [vr + g.k_e * (vr - vh) for vr, vh in zip(v_ref, v_hat)]
        if self.additions["centre_integral"] or self.additions["resting_payload"]:
            x_des = [x_des[0] - self._centre[0], x_des[1] - self._centre[1], x_des[2] - drop]
            v_des = [v_des[0], v_des[1], v_des[2] - ddrop]
        if self.cable_lift_m:
            x_des[2] += self.cable_lift_m
        pd = [g.k_p * (xd - xk) + g.k_d * (vd - vk) for xd, xk, vd, vk in zip(x_des, x, v_des, v)]
        ff, m_eff = self._cable_ff(obs, g.tension_ff, g.ff_tau_s, g.ff_vertical, beta)
        a = self._combine(np.asarray(ref.q0_acc_m_s2, dtype=float).tolist(), (pd,), ff, m_eff)
        return self._output(a, dict(pd=np.array(pd), tension_ff=np.array(ff), desired_m=np.array(x_des),
                                    payload_error_m=np.array([pr - ph for pr, ph in zip(p_ref, p_hat)]),
                                    beta=beta), m_eff)
