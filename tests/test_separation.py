"""Robot-robot separation (the damped barrier) and the fade of a neighbour that does not follow
(kernels.dissipative_step; docs/CONTROL.md "Faults"): numbers on two-robot closed loops."""
from __future__ import annotations

import numpy as np
import pytest

from flightstack.control.dissipative import DissipativeController
from flightstack.control.types import Neighbour, Observation, ReferenceSample
from flightstack.plan import build_plan
from tests.pointmass import PointMassSwarm, make_mission

ENVELOPE_M = 1.04        # the simulator's prop-envelope contact distance (2 x collision_radius_m 0.52)
ONLY_SEPARATION = {"k_ij": 0.0, "c_ij": 0.0, "k_track": 0.0, "c_track": 0.0, "f_c": 0.0, "k_i": 0.0, "c_i": 0.0}
BARRIER = {"k_sep": 30.0, "c_sep": 20.0, "sep_fraction": 0.95}     # mission/campaigns/faults.yaml


def _ring(gains: dict):
    """Robots 1 and 2 of the faults campaign's ring (5 on 1.2 m: spacing 1.41 m, 2.02 m cables)
    with the law reduced to `gains` (the node and cable springs off unless given)."""
    m = make_mission(n=5, mass_kg=5.0, cable_m=2.02, ring_m=1.2, controller={"gains": gains})
    return [DissipativeController(m, k, build_plan(m, k).design) for k in (1, 2)]


def _closing_pair(gains: dict, closing_m_s: float = 1.0, start_m: float = 1.6, duration_s: float = 3.0):
    """Two robots 1.6 m apart on the x axis, 3 m above a resting payload hook, flying at each
    other at closing_m_s; both run their law on the other's (ideal) track; the autopilot is a
    double integrator following the acceleration setpoint. Returns (distances, final relative
    speed, positive = opening)."""
    ctrls = _ring(gains)
    hh = ctrls[0].design.half_height_m
    ref = ReferenceSample(t_s=0.0, q0_m=np.array([0.0, 0.0, 3.5]), q0_vel_m_s=np.zeros(3), q0_acc_m_s2=np.zeros(3),
                          payload_ref_m=np.array([0.0, 0.0, 1.0 - hh]))
    x = np.array([[-start_m / 2, 0.0, 3.0], [start_m / 2, 0.0, 3.0]])
    v = np.array([[closing_m_s / 2, 0.0, 0.0], [-closing_m_s / 2, 0.0, 0.0]])
    dist, dt = [], 0.02
    for k in range(int(duration_s / dt)):
        t = k * dt
        acc = []
        for i, c in enumerate(ctrls):
            j = 1 - i
            o = Observation(t_s=t, position_m=x[i].copy(), velocity_m_s=v[i].copy(),
                            neighbours=[Neighbour(j + 1, x[j].copy(), v[j].copy())],
                            payload_position_m=np.array([0.0, 0.0, 1.0 - hh]), payload_velocity_m_s=np.zeros(3),
                            attached=False)
            acc.append(c.compute(o, ref).acceleration_m_s2)
        acc = np.array(acc)
        acc[:, 2] = 0.0                      # the vertical loop is not under test: level flight
        v += acc * dt
        x += v * dt
        dist.append(float(np.linalg.norm(x[1] - x[0])))
    return np.array(dist), float(v[1, 0] - v[0, 0])


def test_barrier_stops_two_robots_closing_at_1_m_s_before_the_envelope():
    gains = {**ONLY_SEPARATION, **BARRIER}
    dist, opening = _closing_pair(gains)
    assert dist.min() > ENVELOPE_M + 0.15                   # stopped at 1.21 m (contact 1.04 m)
    assert dist.min() < 0.95 * 1.41                          # it did act (inside its activation)
    assert 0.0 <= opening < 0.45                             # leaves slowly (0.37 m/s): damped
    fast, _ = _closing_pair(gains, closing_m_s=2.0)
    assert fast.min() > ENVELOPE_M + 0.05                    # 2 m/s (twice the carry speed): 1.13 m


def test_without_barrier_they_touch_and_a_spring_alone_bounces_them_back_fast():
    dist, _ = _closing_pair(ONLY_SEPARATION)
    assert dist.min() < ENVELOPE_M                           # nothing else in this loop stops them
    spring = {**ONLY_SEPARATION, "k_sep": 30.0, "sep_fraction": 0.95}
    _, opening = _closing_pair(spring)
    # the old spring alone is conservative: the pair leaves the barrier as fast as it came in
    # (in and out of contact at the threshold, docs/CONTROL.md "Faults"); at 2 m/s it touches
    assert opening > 0.95
    fast, _ = _closing_pair(spring, closing_m_s=2.0)
    assert fast.min() < ENVELOPE_M


def test_separation_terms_by_hand_spring_and_damper_on_the_distance_rate():
    c = _ring({**ONLY_SEPARATION, **BARRIER})[0]
    hh = c.design.half_height_m
    ref = ReferenceSample(t_s=0.0, q0_m=np.array([0.0, 0.0, 3.5]), q0_vel_m_s=np.zeros(3), q0_acc_m_s2=np.zeros(3),
                          payload_ref_m=np.array([0.0, 0.0, 1.0 - hh]))

    def sep(v_own):
        o = Observation(t_s=0.0, position_m=np.array([-0.6, 0.0, 3.0]), velocity_m_s=np.array(v_own, float),
                        neighbours=[Neighbour(2, np.array([0.6, 0.0, 3.0]), np.zeros(3))],
                        payload_position_m=np.array([0.0, 0.0, 1.0 - hh]), payload_velocity_m_s=np.zeros(3),
                        attached=False)
        c.reset()
        return c.compute(o, ref).terms["separation"].copy()

    d_sep = 0.95 * c.params["design_spacing_m"]
    spring = -30.0 * (d_sep - 1.2)                                         # pushes robot 1 to -x
    assert sep([0.0, 0, 0]) == pytest.approx([spring, 0, 0])
    s = min(1.0, (d_sep - 1.2) / (d_sep - 0.75 * c.params["design_spacing_m"]))
    assert sep([0.5, 0, 0]) == pytest.approx([spring - 20.0 * s * 0.5, 0, 0])   # closing: pushed off harder
    assert sep([-0.5, 0, 0]) == pytest.approx([spring + 20.0 * s * 0.5, 0, 0])  # opening: braked
    c.params["design_spacing_m"] = 1.2 / 0.95 - 1e-6                          # just outside: nothing
    assert sep([0.5, 0, 0]) == pytest.approx([0.0, 0, 0])


def test_a_neighbour_off_the_reference_velocity_fades_out_of_the_node_springs():
    follow = 0.5
    c = _ring({"follow_speed_m_s": follow, **BARRIER})[0]
    hh = c.design.half_height_m
    ref = ReferenceSample(t_s=0.0, q0_m=np.array([0.0, 0.0, 3.5]), q0_vel_m_s=np.array([1.0, 0.0, 0.0]),
                          q0_acc_m_s2=np.zeros(3), payload_ref_m=np.array([0.0, 0.0, 1.0 - hh]))

    def terms(nb_v, nb_x=(0.2, 1.3, 3.0)):
        o = Observation(t_s=0.0, position_m=np.array([1.2, 0.0, 3.0]), velocity_m_s=np.array([1.0, 0.0, 0.0]),
                        neighbours=[Neighbour(2, np.array(nb_x, float), np.array(nb_v, float))],
                        payload_position_m=np.array([0.0, 0.0, 1.0 - hh]), payload_velocity_m_s=np.array([1.0, 0, 0]),
                        attached=False)
        c.reset()
        return c.compute(o, ref).terms

    following = terms([1.0, 0.0, 0.0])              # moves with the reference: weight 1
    half = terms([1.0 - 1.5 * follow, 0.0, 0.0])    # 1.5 x follow_speed behind: weight 0.5
    holding = terms([0.0, 0.0, 0.0])                # an autopilot in HOLD: 1 m/s behind, weight 0
    assert following["neighbours_used"] == 1 and holding["neighbours_used"] == 0
    assert np.allclose(half["spring_nodes"], 0.5 * (following["spring_nodes"] + holding["spring_nodes"]))
    assert not np.allclose(following["spring_nodes"], holding["spring_nodes"], atol=0.1)
    # the separation barrier still sees it: a holding neighbour 1 m away pushes this robot off
    close = terms([0.0, 0.0, 0.0], nb_x=(1.2, 1.0, 3.0))
    assert close["neighbours_used"] == 0 and close["separation"][1] < -3.0


def test_bearing_pulls_tangentially_back_to_the_design_azimuth_by_hand():
    c = _ring({**ONLY_SEPARATION, "k_bearing": 20.0})[0]
    hh = c.design.half_height_m
    az = c.params["bearing_rad"]
    ref = ReferenceSample(t_s=0.0, q0_m=np.array([0.0, 0.0, 3.5]), q0_vel_m_s=np.zeros(3), q0_acc_m_s2=np.zeros(3),
                          payload_ref_m=np.array([0.0, 0.0, 1.0 - hh]))
    a = az + 0.3                                                 # 0.3 rad ahead (counter-clockwise)
    o = Observation(t_s=0.0, position_m=np.array([1.2 * np.cos(a), 1.2 * np.sin(a), 3.0]), velocity_m_s=np.zeros(3),
                    payload_position_m=np.array([0.0, 0.0, 1.0 - hh]), payload_velocity_m_s=np.zeros(3),
                    attached=False)
    b = c.compute(o, ref).terms["bearing"]
    assert np.allclose(b, 20.0 * 0.3 * np.array([np.sin(a), -np.cos(a), 0.0]))   # clockwise, 6 N


def _hold_ring_rotation(gains: dict) -> tuple[float, float]:
    """Point-mass faults ring (5 robots, 1.2 m, 2.02 m cables, 5 kg) carrying 12 m east at 1 m/s;
    robot 3's autopilot holds its position from t = 9 to 13 s (HOLD after a lost link) and then
    re-enters (law reset). Returns (largest mean azimuth rotation of the other four around the
    payload, deg; smallest robot-robot distance, m) from t = 9 s on."""
    m = make_mission(n=5, mass_kg=5.0, cable_m=2.02, ring_m=1.2, controller={"gains": gains},
                     goals=[{"type": "lift", "altitude_m": 4.0}, {"type": "goto", "position_m": [12.0, 0, 4.0]},
                            {"type": "hold", "duration_s": 100}])
    sw = PointMassSwarm(m, seed=1)
    sw.run(9.0)
    sw.active[2], sw.clear_target[2] = False, sw.X[2].copy()
    sw.run(4.0)
    sw.active[2] = True
    sw.ctrl[2].reset()
    r = sw.run(8.0)
    t, rob, pay = r["t_s"], r["robots_m"], r["payload_m"]
    late = t > 9.0
    others = [0, 1, 3, 4]
    az = np.arctan2(rob[:, others, 1] - pay[:, None, 1], rob[:, others, 0] - pay[:, None, 0]) - sw.design.azimuth_rad[others]
    rot = np.degrees(np.abs(np.angle(np.exp(1j * az).mean(axis=1))))
    dist = np.linalg.norm(rob[:, :, None] - rob[:, None], axis=-1) + 99.0 * np.eye(5)
    return float(rot[late].max()), float(dist[late].min())


def test_a_neighbour_in_hold_turns_the_ring_less_with_the_bearing_term():
    base = {"tau_hor_s": 2.0}
    rot0, d0 = _hold_ring_rotation(base)
    rot1, d1 = _hold_ring_rotation({**base, **BARRIER, "follow_speed_m_s": 0.5, "k_bearing": 20.0})
    assert rot0 > 20.0                  # measured 27 deg: the holding robot drags the ring round
    assert rot1 < 10.0                  # measured 6 deg
    assert d1 > d0 and d1 > 1.2         # and the pair that came closest stays further apart (1.15 -> 1.24 m)


def test_separation_in_3d_pushes_a_stacked_pair_apart_along_their_offset():
    """sep_z_weight 1: the distance and push are 3-D (the envelopes are spheres); 0: horizontal."""

    def sep(wz, own=(-0.25, 0.0, 3.0), nb=(0.25, 0.0, 3.8)):
        c = _ring({**ONLY_SEPARATION, **BARRIER, "sep_z_weight": wz})[0]
        h = c.design.half_height_m
        ref = ReferenceSample(t_s=0.0, q0_m=np.array([0.0, 0.0, 3.5]), q0_vel_m_s=np.zeros(3),
                              q0_acc_m_s2=np.zeros(3), payload_ref_m=np.array([0.0, 0.0, 1.0 - h]))
        o = Observation(t_s=0.0, position_m=np.array(own, float), velocity_m_s=np.zeros(3),
                        neighbours=[Neighbour(2, np.array(nb, float), np.zeros(3))],
                        payload_position_m=np.array([0.0, 0.0, 1.0 - h]), payload_velocity_m_s=np.zeros(3),
                        attached=False)
        return c.compute(o, ref).terms["separation"].copy(), 0.95 * c.params["design_spacing_m"]

    flat, d_sep = sep(0.0)
    assert flat == pytest.approx([-30.0 * (d_sep - 0.5), 0.0, 0.0])       # horizontal only
    s3, _ = sep(1.0)
    d = np.hypot(0.5, 0.8)
    assert s3 == pytest.approx(30.0 * (d_sep - d) / d * np.array([-0.5, 0.0, -0.8]))   # down and out
    far, _ = sep(1.0, nb=(0.25, 0.0, 4.5))                                 # 3-D 1.6 m: outside
    assert far == pytest.approx([0.0, 0.0, 0.0])


# -- a neighbour in HOLD in the field geometry (faults preset: 5 robots, 3.5 m cables, 2.0 m ring) --

FAULTS_GAINS = {**BARRIER, "follow_speed_m_s": 0.5, "tau_hor_s": 2.0}   # mission/campaigns/faults.yaml


def _field(controller: dict):
    return make_mission(n=5, mass_kg=5.0, cable_m=3.5, ring_m=2.0, controller=controller)


def _pass_a_holding_neighbour(formation_gains: dict, gains: dict | None = None, lateral_m: float = 0.3,
                              duration_s: float = 8.0):
    """Formation robot 1 (design slot 2.0 m east of the payload) follows its slot as the ring
    carries east at 1 m/s; a neighbour whose autopilot holds (velocity 0) hangs 2.5 m ahead of the
    slot, lateral_m to its north, at the same altitude. The robot's autopilot is a double
    integrator on the acceleration setpoint (level flight); the neighbour is perceived ideally.
    Returns (closest distance, largest distance from the own slot)."""
    from flightstack.control.baselines import FormationController
    m = _field({"type": "formation", "gains": {**FAULTS_GAINS, **(gains or {})}, "formation_gains": formation_gains})
    c = FormationController(m, 1, build_plan(m, 1).design)
    p0 = np.array([0.0, 0.0, 4.0])                      # payload reference at the start
    q0_off = np.array([0.0, 0.0, c.node_offset_m])
    x = p0 + q0_off + c.d[0]
    v = np.array([1.0, 0.0, 0.0])
    hold = x + [2.5, lateral_m, 0.0]
    closest, off_slot, dt = np.inf, 0.0, 0.02
    for k in range(int(duration_s / dt)):
        t = k * dt
        p_ref = p0 + [t, 0.0, 0.0]
        ref = ReferenceSample(t_s=t, q0_m=p_ref + q0_off, q0_vel_m_s=np.array([1.0, 0.0, 0.0]),
                              q0_acc_m_s2=np.zeros(3), payload_ref_m=p_ref)
        o = Observation(t_s=t, position_m=x.copy(), velocity_m_s=v.copy(),
                        neighbours=[Neighbour(2, hold.copy(), np.zeros(3))],
                        payload_position_m=p_ref.copy(), payload_velocity_m_s=np.array([1.0, 0.0, 0.0]))
        a = c.compute(o, ref).acceleration_m_s2.copy()
        a[2] = 0.0
        v += a * dt
        x += v * dt
        closest = min(closest, float(np.linalg.norm(x - hold)))
        off_slot = max(off_slot, float(np.linalg.norm((ref.q0_m + c.d[0] - x)[:2])))
    return closest, off_slot


def test_formation_without_a_barrier_flies_into_a_neighbour_in_hold():
    closest, off_slot = _pass_a_holding_neighbour({})
    assert closest < 0.5 * ENVELOPE_M                   # its slot passes 0.3 m from it: so does the robot
    assert off_slot < 0.3


def test_formation_with_the_law_s_barrier_gives_way_to_a_neighbour_in_hold():
    closest, off_slot = _pass_a_holding_neighbour({"sep_share": 1.0, "follow_speed_m_s": 0.5})
    assert closest > ENVELOPE_M + 0.15                   # passes it with its envelope clear
    assert off_slot < 1.6                                # gives way (1.43 m off its slot) and comes back
    # head-on (no lateral offset) the barrier only holds the robot back until its slot drags it
    # through: a weak spot (CONTROL.md "A neighbour in HOLD")
    closest, _ = _pass_a_holding_neighbour({"sep_share": 1.0}, lateral_m=0.0)
    assert closest < 0.1


def test_separation_damper_full_strength_at_the_own_prop_envelope():
    from flightstack.control import kernels as K
    m = _field({"gains": {**FAULTS_GAINS, "sep_full_envelopes": 1.0}})
    c = DissipativeController(m, 1, build_plan(m, 1).design)
    assert c.params["sep_full_m"] == pytest.approx(2 * 0.52)          # 2 x vehicle_half_width_m
    off = DissipativeController(_field({"gains": FAULTS_GAINS}), 1, build_plan(_field({}), 1).design)
    assert off.params["sep_full_m"] == 0.0                            # unset: 0.75 x the spacing
    spacing = float(c.params["design_spacing_m"])
    assert spacing == pytest.approx(2 * 2.0 * np.sin(np.pi / 5))     # 2.35 m on the 2.0 m ring
    d_sep = 0.95 * spacing
    # closing at 1 m/s, 1.5 m apart: the damper at s = (d_sep - 1.5) / (d_sep - d_full)
    for d_full in (K.SEP_ENVELOPE_FRACTION * spacing, 2 * 0.52):
        f = np.zeros(3)
        K.separation_force(np.zeros(3), np.array([0.5, 0.0, 0.0]), np.array([[1.5, 0.0, 0.0]]),
                           np.array([[-0.5, 0.0, 0.0]]), np.ones(1), 30.0, 20.0, d_sep, d_full, 0.0, f)
        s_ramp = min(1.0, (d_sep - 1.5) / (d_sep - d_full))
        assert f[0] == pytest.approx(-(30.0 * (d_sep - 1.5) + 20.0 * s_ramp * 1.0))
    assert (d_sep - 1.5) / (d_sep - 2 * 0.52) == pytest.approx(0.615, abs=1e-3)   # 1.0 at the old 1.76 m
