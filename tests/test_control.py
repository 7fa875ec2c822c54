"""The dissipative outer loop: hand-computed terms, signs, saturation, capability, and point-mass
closed loops (transport, Theorem 2, unplug-and-play, limited perception, noise/dropouts)."""
from __future__ import annotations

import dataclasses
import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from flightstack.control import make_controller
from flightstack.control.dissipative import DissipativeController, resolve_gains
from flightstack.control.kernels import node_springs, saturate, virtual_node
from flightstack.plan import build_plan
from flightstack.control.types import Neighbour, Observation, ReferenceSample
from tests.pointmass import Noise, PointMassSwarm, make_mission

Z = 1.0   # the hand-computed configuration hangs 1 m up (payload off the ground)
GAINS = {"k_ij": 10.0, "c_ij": 6.0, "k_i": 20.0, "c_i": 10.0, "f_c": 4.0, "k_track": 10.0, "c_track": 6.0}


def controller(m, k: int = 1) -> DissipativeController:
    return DissipativeController(m, k, build_plan(m, k).design)


def vnode(p, v, pay, pay_v, h_c, dh_c):
    """kernels.virtual_node as (q, dq, k_d)."""
    q, dq = np.empty(3), np.empty(3)
    k_d = virtual_node(np.asarray(p, float), np.asarray(v, float), np.asarray(pay, float), np.asarray(pay_v, float),
                       h_c, dh_c, q, dq)
    return q, dq, k_d


def springs(q_i, dq_i, q_e, dq_e, w, k, c, l0):
    """kernels.node_springs as (spring (3,), damper (3,)) per unit k_d."""
    sx, sy, dx, dy = node_springs(np.asarray(q_i, float), np.asarray(dq_i, float), np.atleast_2d(q_e).astype(float),
                                  np.atleast_2d(dq_e).astype(float), np.asarray(w, float), k, c, l0)
    return np.array([sx, sy, 0.0]), np.array([dx, dy, 0.0])


def sat(a, mass_kg, max_thrust_n, tilt_rad, g):
    ax, ay, az, s = saturate(a[0], a[1], a[2], mass_kg, max_thrust_n, tilt_rad, g)
    return np.array([ax, ay, az]), s


def two_robot_controller():
    """Robot 1 of 2; hooks at the robot centres; payload hook at (0, 0, Z) (hanging: Z = 1 m);
    node layer z = Z + 2; rest lengths l_12(0) = 3, l_10(0) = 1.5, l_1(0) = 1."""
    m = make_mission(n=2, mass_kg=2.0, cable_m=2.0, ring_m=1.0,
                     controller={"hook_below_robot_m": 0.0, "gains": GAINS, "tilt_max_deg": 80.0})
    d = build_plan(m, 1).design
    d = dataclasses.replace(d, l_ij0_m=3.0, l_i00_m=1.5,
                            node_centre_rest_m=np.array([1.5, 1.5]), l_i0_m=np.array([1.0, 1.0]))
    c = DissipativeController(m, 1, d)
    hh = d.half_height_m
    ref = ReferenceSample(t_s=0.0, q0_m=np.array([0.0, 0.0, Z + 2.0]), q0_vel_m_s=np.zeros(3),
                          q0_acc_m_s2=np.zeros(3), payload_ref_m=np.array([0.0, 0.0, Z - hh]))
    return c, ref, hh


def obs(pos, vel, nb_pos, hh, attached=False, force=None):
    up = np.array([0.0, 0.0, Z])
    return Observation(t_s=0.0, position_m=np.array(pos, float) + up, velocity_m_s=np.array(vel, float),
                       neighbours=[Neighbour(2, np.array(nb_pos, float) + up, np.zeros(3))],
                       payload_position_m=np.array([0.0, 0.0, Z - hh]), payload_velocity_m_s=np.zeros(3),
                       cable_force_n=force, attached=attached)


def test_virtual_node_formula_and_kd():
    q, dq, k_d = vnode([1.0, 0.0, 1.0], [0.0, 0.0, 0.5], np.zeros(3), np.zeros(3), 2.0, 0.0)
    assert np.allclose(q, [2.0, 0.0, 2.0])                # cable line extended to h_c
    assert k_d == pytest.approx(0.5)                      # (h_p - h_i)/(h_p - h_c) = -1/-2
    # climbing robot: s = (h_c-h)/(h-h_p), ds/dt = -1 -> the node moves inwards at 1 m/s, stays at h_c
    assert np.allclose(dq, [-1.0, 0.0, 0.0])


def test_terms_by_hand_static():
    c, ref, hh = two_robot_controller()
    out = c.compute(obs([1, 0, 1], [0, 0, 0], [-1, 0, 1], hh), ref)
    t = out.terms
    # q_1 = (2,0,2), q_2 = (-2,0,2), l_12 = 4: -k_d k_ij (1 - 3/4)(4,0) = (-5,0);
    # centre: -k_d k_track (1 - 1.5/2)(2,0) = (-2.5,0)
    assert np.allclose(out.virtual_node_m, [2, 0, Z + 2])
    assert np.allclose(t["spring_nodes"], [-7.5, 0, 0])
    # node-robot: k_i (1 - 1/sqrt2)(1,0,1)
    assert np.allclose(t["spring_robot"], 20 * (1 - 1 / math.sqrt(2)) * np.array([1, 0, 1]))
    for k in ("damping_nodes", "friction", "damping_robot", "tension_ff"):
        assert np.allclose(t[k], 0.0), k
    f = t["spring_nodes"] + t["spring_robot"]
    assert np.allclose(out.acceleration_m_s2, f / c.mass_kg)


def test_terms_by_hand_moving():
    c, ref, hh = two_robot_controller()
    out = c.compute(obs([1, 0, 1], [0, 0, 0.5], [-1, 0, 1], hh), ref)
    t = out.terms
    # dq_1 = (-1,0,0): neighbour damper -k_d c_ij (d.dd/l^2) d = -0.5*6*(-4/16)*(4,0) = (3,0),
    # centre damper -0.5*6*(-2/4)*(2,0) = (3,0); friction -0.5*4*(-1,0) = (2,0)
    assert np.allclose(t["damping_nodes"], [6.0, 0, 0])
    assert np.allclose(t["friction"], [2.0, 0, 0])
    # node-robot damper: e = (1,0,1), de = (-1,0,-0.5): c_i/2 * (-1.5) e = (-7.5,0,-7.5)
    assert np.allclose(t["damping_robot"], [-7.5, 0, -7.5])


def test_tension_feed_forward_compensates_pull_and_caps_at_capability():
    c, ref, hh = two_robot_controller()
    base = c.compute(obs([1, 0, 1], [0, 0, 0], [-1, 0, 1], hh), ref).terms["a_unsaturated"]
    c2, _, _ = two_robot_controller()
    pull = np.array([-3.0, 0.0, -8.0])          # the cable pulls towards the payload
    out = c2.compute(obs([1, 0, 1], [0, 0, 0], [-1, 0, 1], hh, attached=True, force=pull), ref)
    # thrust compensates the horizontal pull; the vertical share is left to the autopilot's
    # hover-thrust estimate by default (tension_ff_z = 0)
    assert np.allclose(out.terms["tension_ff"], [3.0, 0.0, 0.0])
    # weak robot: capability f_max = 0.52*88*0.6 - 2.6 g < 2 N: feed-forward capped at f_max
    m = make_mission(n=2, robots_list=[{"thrust_scale": 0.6, "controller": {"tension_ff_z": 1.0}}, {}])
    weak = controller(m, 1)
    assert weak.f_max_n == pytest.approx(0.52 * 88 * 0.6 - 2.6 * 9.81, abs=1e-6)
    o = Observation(0.0, np.array([1.0, 0, 3.0]), np.zeros(3), [], np.array([0.0, 0, 1.0]), np.zeros(3),
                    np.array([0.0, 0, -20.0]), True)
    r = ReferenceSample(0.0, np.array([0, 0, 5.0]), np.zeros(3), np.zeros(3), np.array([0, 0, 1.0]))
    assert np.linalg.norm(weak.compute(o, r).terms["tension_ff"]) == pytest.approx(weak.f_max_n)
    assert base[0] < out.terms["a_unsaturated"][0]


def test_springs_restore_and_dampers_dissipate():
    """Per edge: the spring force points towards the rest length (pulls a stretched edge in,
    pushes a compressed one out, magnitude k |l - l0|), the damper never feeds power into the
    relative motion, both are horizontal; edges with w = 0 exert nothing."""
    rng = np.random.default_rng(3)
    n_stretched = n_compressed = 0
    for _ in range(300):
        qi, qj = rng.normal(0, 2, 3), rng.normal(0, 2, 3)
        dqi, dqj = rng.normal(0, 1, 3), rng.normal(0, 1, 3)
        l0 = rng.uniform(0.5, 4.0)
        sp, dp = springs(qi, dqi, qj, dqj, [1.0], 10.0, 6.0, l0)
        d = (qi - qj)[:2]
        l = float(np.hypot(*d))
        radial = float(sp[:2] @ d) / l                         # > 0: pushes i away from j
        assert np.sign(radial) == np.sign(l0 - l) and abs(radial) == pytest.approx(10.0 * abs(l - l0))
        assert np.allclose(sp[:2] - radial * d / l, 0.0, atol=1e-9)   # along the edge
        assert float(dp[:2] @ (dqi - dqj)[:2]) <= 1e-12
        assert sp[2] == 0.0 and dp[2] == 0.0
        n_stretched += l > l0
        n_compressed += l < l0
        zero = springs(qi, dqi, qj, dqj, [0.0], 10.0, 6.0, l0)
        assert np.all(zero[0] == 0.0) and np.all(zero[1] == 0.0)
    assert n_stretched > 50 and n_compressed > 50
    # friction and node-robot damper dissipate: random robot states, power <= 0
    c, ref, hh = two_robot_controller()
    rng = np.random.default_rng(4)
    for _ in range(100):
        v = rng.normal(0, 1, 3)
        out = c.compute(obs([1, 0, 1], v, [-1, 0, 1], hh), ref)
        _, dq, _ = vnode([1.0, 0, 1 + Z], v, [0, 0, Z], np.zeros(3), 2.0 + Z, 0.0)
        assert out.terms["friction"] @ dq <= 1e-12
        assert out.terms["damping_robot"] @ (v - dq) <= 1e-12
        c.reset()


def test_saturation_tilt_and_thrust():
    a, s_ = sat([50.0, 0.0, 0.0], 2.6, 88.0, math.radians(35), 9.81)
    assert s_
    s = a + [0, 0, 9.81]
    assert math.degrees(math.atan2(math.hypot(s[0], s[1]), s[2])) == pytest.approx(35.0)
    a, s_ = sat([0.0, 0.0, 40.0], 2.6, 88.0, math.radians(35), 9.81)
    assert s_ and (a[2] + 9.81) * 2.6 == pytest.approx(0.9 * 88.0)
    a, s_ = sat([0.0, 0.0, -40.0], 2.6, 88.0, math.radians(35), 9.81)
    assert s_ and a[2] + 9.81 == pytest.approx(0.25 * 9.81)          # never free fall
    a, s_ = sat([0.3, -0.2, 0.1], 2.6, 88.0, math.radians(35), 9.81)
    assert not s_ and np.allclose(a, [0.3, -0.2, 0.1])


def test_per_robot_gains_override_and_factory():
    m = make_mission(n=3, controller={"gains": {"k_i": 15.0}}, robots_list=[{}, {"controller": {"k_i": 5.0}}, {}])
    assert resolve_gains(m, 1)["k_i"] == 15.0 and resolve_gains(m, 2)["k_i"] == 5.0
    assert isinstance(make_controller(build_plan(m, 2)), DissipativeController)
    assert make_controller(build_plan(m, 2)).gains["k_i"] == 5.0


def test_design_rest_lengths_make_the_ring_an_equilibrium():
    m = make_mission(n=5)
    c = controller(m, 1)
    d = c.design
    az = d.azimuth_rad
    q = np.stack([d.node_radius_m * np.cos(az), d.node_radius_m * np.sin(az), np.zeros(5)], axis=1)
    sp, _ = springs(q[0], np.zeros(3), q[1:], np.zeros((4, 3)), np.ones(4), 10.0, 0.0, d.l_ij0_m)
    sp0, _ = springs(q[0], np.zeros(3), np.zeros((1, 3)), np.zeros((1, 3)), np.ones(1), 10.0, 0.0, d.l_i00_m)
    assert np.linalg.norm(sp + sp0) < 1e-6
    assert 0.5 * d.node_radius_m[0] < d.l_ij0_m < 2.5 * d.node_radius_m[0]


# ---------------------------------------------------------------- point-mass closed loops

def _angles_from_payload(x, p):
    a = np.sort(np.degrees(np.arctan2(x[:, 1] - p[1], x[:, 0] - p[0])) % 360.0)
    return np.diff(np.append(a, a[0] + 360.0))


def test_carry_20m_and_hold():
    m = make_mission(goals=[{"type": "lift", "altitude_m": 5.0}, {"type": "goto", "position_m": [20.0, 0, 5.0]},
                            {"type": "hold", "duration_s": 100}])
    r = PointMassSwarm(m, seed=1).run(50.0)
    p, t = r["payload_m"], r["tension_n"]
    assert np.linalg.norm(p[-1] - [20.0, 0.0, 5.0]) < 0.5
    last = t[-50:].mean(axis=0)                                  # last 5 s
    assert (last.max() - last.min()) / last.mean() < 0.15
    assert last.sum() == pytest.approx(4.0 * 9.81 * 2.5 / math.sqrt(2.5 ** 2 - 1.4 ** 2), rel=0.1)
    err = np.linalg.norm(p - r["payload_ref_m"], axis=1)
    assert np.percentile(err[r["t_s"] > 8.0], 95) < 0.6          # tracking during the carry


def test_theorem2_payload_at_node_centroid():
    m = make_mission(n=5, goals=[{"type": "lift", "altitude_m": 4.0}, {"type": "hold", "duration_s": 100}])
    sw = PointMassSwarm(m, seed=4, noise=Noise(gnss_m=0.0, neighbour_m=0.0, payload_m=0.0, tension_n=0.0))
    r = sw.run(25.0)
    nodes, p = r["nodes_m"][-20:], r["payload_m"][-20:]
    centroid = nodes[:, :, :2].mean(axis=1)
    assert np.max(np.linalg.norm(centroid - p[:, :2], axis=1)) < 0.05
    # and the formation is not trivially collapsed: nodes well outside the payload
    assert np.min(np.linalg.norm(nodes[-1, :, :2] - p[-1, :2], axis=1)) > 1.0


def test_unplug_three_settle_into_equilateral_triangle():
    m = make_mission(events=[{"type": "release", "t_s": 15.0, "robot": 2}])
    r = PointMassSwarm(m, seed=2).run(35.0)
    keep = [0, 2, 3]
    k = np.searchsorted(r["t_s"], 15.0 + 20.0) - 1
    sep = _angles_from_payload(r["robots_m"][k][keep], r["payload_m"][k])
    assert np.all(np.abs(sep - 120.0) < 10.0), sep
    t = r["tension_n"][k - 20:k].mean(axis=0)
    assert t[1] == 0.0 and (t[keep].max() - t[keep].min()) / t[keep].mean() < 0.15
    assert r["payload_m"][k][2] > 4.5


def test_limited_perception_range_still_converges():
    # 1.5 m: nodes ~2.9 m apart, so robots see no neighbour; only q_0 and the payload hold them
    m = make_mission(robots_list=[{"perception_range_m": 1.5}] * 4,
                     goals=[{"type": "lift", "altitude_m": 5.0}, {"type": "goto", "position_m": [10.0, 0, 5.0]},
                            {"type": "hold", "duration_s": 100}])
    r = PointMassSwarm(m, seed=5).run(35.0)
    assert np.linalg.norm(r["payload_m"][-1] - [10.0, 0.0, 5.0]) < 0.5
    sep = _angles_from_payload(r["robots_m"][-1], r["payload_m"][-1])
    assert np.all(np.abs(sep - 90.0) < 15.0)


def test_noise_dropouts_and_steady_wind():
    m = make_mission(goals=[{"type": "lift", "altitude_m": 5.0}, {"type": "goto", "position_m": [10.0, 5.0, 5.0]},
                            {"type": "hold", "duration_s": 100}])
    noise = Noise(gnss_m=0.05, neighbour_m=0.1, payload_m=0.15, tension_n=1.0,
                  neighbour_dropout=0.3, payload_dropout=0.3)
    # plus a steady push on every robot (wind-like): the payload-anchored centre removes the offset
    r = PointMassSwarm(m, seed=6, noise=noise, wind_force_n=(1.5, 1.0, 0.0)).run(45.0)
    assert np.linalg.norm(r["payload_m"][-1] - [10.0, 5.0, 5.0]) < 0.5
    last = r["tension_n"][-50:].mean(axis=0)
    assert (last.max() - last.min()) / last.mean() < 0.2
    d = np.linalg.norm(r["robots_m"][:, :, None, :2] - r["robots_m"][:, None, :, :2], axis=3)
    d[:, np.arange(4), np.arange(4)] = np.inf
    assert d.min() > 1.0                                        # no collisions on the way


def test_heterogeneous_capability_weaker_robot_carries_less():
    m = make_mission(robots_list=[{}, {"counterweight_kg": 0.5}, {"counterweight_kg": 0.5}, {}], mass_kg=3.0)
    r = PointMassSwarm(m, seed=7).run(40.0)
    t = r["tension_n"][r["t_s"] > 15.0].mean(axis=0)
    # the counterweighted robots 2 and 3 (capability 15.4 N vs 20.3 N) carry less
    assert max(t[1], t[2]) < 0.97 * min(t[0], t[3])
    assert np.linalg.norm(r["payload_m"][-1] - [0.0, 0.0, 5.0]) < 0.5


def test_resting_payload_is_not_a_pendulum():
    """Before lift-off the reference payload rests on the ground: a perceived payload dragged
    towards a robot must not move its virtual node (no chase), and no pull is fed forward."""
    m = make_mission(n=4)
    c = controller(m, 1)
    ref = ReferenceSample(0.0, np.array([0, 0, c.design.node_offset_m + 0.125]), np.zeros(3), np.zeros(3),
                          np.array([0.0, 0.0, 0.125]))
    x = np.array([1.4, 0.0, 0.125 + c.design.robot_altitude_above_payload_m(0)])
    outs = []
    for pay_x in (0.0, 0.5):
        o = Observation(0.0, x, np.zeros(3), [], np.array([pay_x, 0.0, 0.125]), np.zeros(3),
                        np.array([-15.0, 0.0, -10.0]), True)
        outs.append(c.compute(o, ref))
        c.reset()
    assert np.allclose(outs[0].virtual_node_m, outs[1].virtual_node_m)
    assert np.allclose(outs[1].terms["tension_ff"], 0.0) and outs[1].terms["beta"] == 0.0
    # hanging 2 m up: the perceived payload counts (node moves inwards as the payload comes closer)
    up = np.array([0.0, 0.0, 2.0])
    ref2 = ReferenceSample(0.0, ref.q0_m + up, np.zeros(3), np.zeros(3), ref.payload_ref_m + up)
    n = [c.compute(Observation(0.0, x + up, np.zeros(3), [], np.array([px, 0.0, 2.125]), np.zeros(3), None, True),
                   ref2).virtual_node_m for px in (0.0, 0.5)]
    assert n[1][0] < n[0][0] - 0.3


def test_cable_longer_than_planned_still_shares_the_load():
    """Robot 1's real cable is 0.3 m longer than the mission says: the geometry every robot
    derives is inconsistent, which a proportional admittance alone left at a 2.15 split (6.5 N
    vs 14 N); the integral on the vertical share brings every robot to its planned share and the
    payload-altitude anchor keeps the common mode on the reference."""
    m = make_mission(goals=[{"type": "lift", "altitude_m": 5.0}, {"type": "hold", "duration_s": 100}])
    sw = PointMassSwarm(m, seed=3)
    sw.L[0] += 0.3
    sw.k_c = 8000.0 / sw.L
    r = sw.run(40.0)
    t = r["tension_n"][r["t_s"] > 30.0].mean(axis=0)
    assert t.max() / t.min() < 1.1, t
    assert abs(r["payload_m"][-1][2] - 5.0) < 0.2


# ---- robustness terms added for the fault campaign (CONTROL.md, "Faults") -----------------------

def _obs_at(t, pos, nbs, hh, attached=False):
    """Robot at pos (relative to the hanging payload's hook height Z), neighbours [(id, pos)]."""
    up = np.array([0.0, 0.0, Z])
    return Observation(t_s=t, position_m=np.array(pos, float) + up, velocity_m_s=np.zeros(3),
                       neighbours=[Neighbour(k, np.array(p, float) + up, np.zeros(3)) for k, p in nbs],
                       payload_position_m=np.array([0.0, 0.0, Z - hh]), payload_velocity_m_s=np.zeros(3),
                       cable_force_n=None, attached=attached)


def test_horizontal_integral_grows_along_the_virtual_force_and_is_capped():
    c, ref, hh = two_robot_controller()
    g = c.gains
    assert g["tau_hor_s"] == 0.0                  # off by default: missions with wind turn it on
    g["tau_hor_s"] = 2.0
    first = c.compute(_obs_at(0.0, [1, 0, 1], [(2, [-1, 0, 1])], hh), ref)
    f_virt = sum(first.terms[k] for k in ("spring_nodes", "damping_nodes", "friction", "separation",
                                          "spring_robot", "damping_robot"))[:2]
    assert np.allclose(first.terms["hold"][:2], 0.0)                   # nothing integrated yet
    out = c.compute(_obs_at(0.02, [1, 0, 1], [(2, [-1, 0, 1])], hh), ref)
    # one 20 ms step of dt/tau_hor of the (unchanged) virtual force
    assert np.allclose(out.terms["hold"][:2], f_virt * 0.02 / g["tau_hor_s"], rtol=1e-6, atol=1e-9)
    for k in range(2, 4000):
        out = c.compute(_obs_at(0.02 * k, [1, 0, 1], [(2, [-1, 0, 1])], hh), ref)
    cap = 0.5 * c.f_max_n
    assert np.linalg.norm(out.terms["hold"][:2]) == pytest.approx(cap, rel=1e-6)
    assert float(out.terms["hold"][0]) < 0 and f_virt[0] < 0            # same direction as the force
    c.reset()
    assert np.allclose(c.state["hold_hor_n"], 0.0)


def test_robot_below_the_payload_hook_or_beyond_any_cable_is_no_neighbour():
    c, ref, hh = two_robot_controller()
    alone = c.compute(_obs_at(0.0, [1, 0, 1], [], hh), ref).terms["spring_nodes"]
    c.reset()
    fallen = c.compute(_obs_at(0.0, [1, 0, 1], [(2, [-1, 0, -0.9])], hh), ref).terms   # on the ground
    assert fallen["neighbours_used"] == 0 and np.allclose(fallen["spring_nodes"], alone)
    c.reset()
    far = c.compute(_obs_at(0.0, [1, 0, 1], [(2, [-4.5, 0, 1])], hh), ref).terms       # 4.5 m > 2 m cable
    assert far["neighbours_used"] == 0 and np.allclose(far["spring_nodes"], alone)
    c.reset()
    member = c.compute(_obs_at(0.0, [1, 0, 1], [(2, [-1, 0, 1])], hh), ref).terms
    assert member["neighbours_used"] == 1 and np.allclose(member["spring_nodes"], [-7.5, 0, 0])


def test_lost_neighbour_is_held_fading_and_not_doubled_when_reacquired():
    c, ref, hh = two_robot_controller()
    c.gains["tau_hor_s"] = 0.0
    hold = c.gains["neighbour_hold_s"]
    seen = c.compute(_obs_at(0.0, [1, 0, 1], [(7, [-1, 0, 1])], hh), ref).terms["spring_nodes"]
    alone = np.array([-2.5, 0, 0])                                    # the centre spring alone (above)
    lost = c.compute(_obs_at(0.25 * hold, [1, 0, 1], [], hh), ref).terms
    # held at its last place with weight 1 - age/hold: the neighbour part of the force scales by 0.75
    assert np.allclose(lost["spring_nodes"], alone + 0.75 * (seen - alone))
    assert lost["neighbours_used"] == 0                               # int(sum of weights) = int(0.75)
    again = c.compute(_obs_at(0.5 * hold, [1, 0, 1], [(8, [-1.1, 0, 1])], hh), ref).terms
    assert again["neighbours_used"] == 1                              # new id 0.1 m away: the same robot
    assert c.held_track_ids() == [8]
    gone = c.compute(_obs_at(0.5 * hold + 1.01 * hold, [1, 0, 1], [], hh), ref).terms
    assert np.allclose(gone["spring_nodes"], alone) and not c.held_track_ids()


def test_separation_pushes_apart_only_inside_the_design_fraction():
    c, ref, hh = two_robot_controller()
    c.gains["tau_hor_s"] = 0.0
    assert c.gains["k_sep"] == 0.0                                 # off by default (CONTROL.md)
    c.gains["k_sep"] = 20.0
    d_sep = c.gains["sep_fraction"] * c.params["design_spacing_m"]   # 0.85 x 2 m
    assert c.params["design_spacing_m"] == pytest.approx(2.0)
    out = c.compute(_obs_at(0.0, [0.2, 0, 1], [(2, [-0.8, 0, 1])], hh), ref).terms   # 1 m apart
    assert np.allclose(out["separation"], [c.gains["k_sep"] * (d_sep - 1.0), 0, 0])
    c.reset()
    out = c.compute(_obs_at(0.0, [1, 0, 1], [(2, [-0.75, 0, 1])], hh), ref).terms    # 1.75 m > 1.7 m
    assert np.allclose(out["separation"], 0.0)


def test_rest_length_uses_the_edges_the_law_sees_robot_distance_not_node_distance():
    """limited_vision: robots 1.98 m apart see each other (2.5 m range), their nodes are 2.98 m
    apart; the rest length must come from those robot-robot edges (it was 0: the ring collapsed)."""
    from mission.loader import load_mission
    m = load_mission("mission/limited_vision.yaml")
    d = build_plan(m, 1).design
    node_spacing = 2 * d.node_radius_m[0] * math.sin(math.pi / m.robot_count)
    assert 2 * d.radius_m[0] * math.sin(math.pi / m.robot_count) < 2.5 < node_spacing
    assert d.l_ij0_m == pytest.approx(node_spacing, rel=1e-6)     # exact for a ring of neighbours


# ---- properties of the law on random steps ------------------------------------------------------

def _random_steps(c, rng, n_steps):
    """Observations and references around robot 1's design slot: neighbours dropping out and
    re-acquired under new ids, payload and cable force sometimes unknown, the reference resting,
    lifting off (0 < beta < 1) and hanging, repeated clocks, hard accelerations (saturation)."""
    d, hh = c.design, c.design.half_height_m
    slots = np.stack([d.radius_m * np.cos(d.azimuth_rad), d.radius_m * np.sin(d.azimuth_rad),
                      hh + d.vertical_m + d.hook_below_m], axis=1)
    t = 0.0
    for k in range(n_steps):
        t += float(rng.choice([0.0, 0.02, 0.02, 0.05, 0.3]))
        z_pay = float(rng.choice([hh, hh + 0.1, 1.0, 2.0]))            # resting, lifting, hanging
        pay = np.array([rng.normal(0, 0.1), rng.normal(0, 0.1), z_pay])
        ref = ReferenceSample(t, pay + [0, 0, d.node_offset_m] + rng.normal(0, 0.05, 3), rng.normal(0, 0.3, 3),
                              rng.normal(0, 3.0 if k % 7 == 0 else 0.3, 3), pay + rng.normal(0, 0.05, 3))
        nbs = [Neighbour(int(10 * j + (k // 40) % 3), pay + slots[j] + rng.normal(0, 0.1, 3), rng.normal(0, 0.2, 3))
               for j in range(1, d.n) if rng.random() > 0.3]
        yield (Observation(t, pay + slots[0] + rng.normal(0, 0.1, 3), rng.normal(0, 0.3, 3), nbs,
                           None if rng.random() < 0.2 else pay + rng.normal(0, 0.05, 3), np.zeros(3),
                           None if rng.random() < 0.1 else np.array([-3.0, 0.0, -12.0]) + rng.normal(0, 3, 3),
                           bool(rng.random() > 0.05)), ref)


@pytest.mark.parametrize("gains", [{}, {"tau_hor_s": 2.0, "k_sep": 20.0, "sep_fraction": 1.2, "tension_ff_z": 1.0}])
def test_setpoint_respects_tilt_and_thrust_limits_and_integrals_their_caps(gains):
    m = make_mission(n=5, mass_kg=6.0, controller={"gains": gains},
                     events=[{"type": "release", "t_s": 3.0, "robot": 2}])
    c = controller(m, 1)
    p, g = c.params, float(c.params["gravity_m_s2"])
    f_max, tan_tilt = c.f_max_n, math.tan(float(p["tilt_max_rad"]))
    n_sat = n_held = 0
    for o, r in _random_steps(c, np.random.default_rng(11), 600):
        out = c.compute(o, r)
        t = out.terms
        s = out.acceleration_m_s2 + [0.0, 0.0, g]
        s_max = 0.9 * float(p["max_thrust_n"]) / t["m_eff"]
        h = math.hypot(s[0], s[1])
        assert 0.25 * g - 1e-9 <= s[2] <= s_max + 1e-9
        assert h <= s[2] * tan_tilt + 1e-9 and h * h + s[2] * s[2] <= s_max * s_max * (1 + 1e-9)
        raw = t["a_unsaturated"]
        if not t["saturated"]:
            assert np.allclose(out.acceleration_m_s2, raw, rtol=0, atol=1e-12 * g)   # (a_z + g) - g
        else:            # the horizontal direction is kept, only shortened
            assert abs(raw[0] * s[1] - raw[1] * s[0]) <= 1e-9 * (1 + h * math.hypot(raw[0], raw[1]))
            assert raw[0] * s[0] + raw[1] * s[1] >= 0.0 and h <= math.hypot(raw[0], raw[1]) + 1e-12
        assert abs(t["hold"][2]) <= f_max and math.hypot(*t["hold"][:2]) <= 0.5 * f_max * (1 + 1e-12)
        assert np.all(np.abs(t["centre_shift_m"]) <= 3.0) and -1.0 <= t["yield_m"] <= 1.0
        assert np.linalg.norm(t["tension_ff"]) <= f_max * (1 + 1e-12)     # capped at capability
        assert 0.02 <= t["k_d"] <= 1.0
        n_sat += t["saturated"]
        n_held += len(c.held_track_ids()) > len(o.neighbours)
    assert n_sat > 20 and n_held > 20                  # the paths were exercised
    if gains:
        assert np.any(c.state["hold_hor_n"] != 0.0)


def test_symmetric_swarm_gives_zero_net_horizontal_force():
    """Six robots on the design ring, all pushed out by 0.3 m, turning about the payload at
    0.2 m/s and pulled by symmetric cables: every robot's horizontal force is the same one
    rotated by its azimuth (radial inwards here), and they sum to zero."""
    m = make_mission(n=6)
    ctrls = [controller(m, k) for k in range(1, 7)]
    d = ctrls[0].design
    hh = d.half_height_m
    pay = np.array([0.5, -0.3, 3.0])
    ref = ReferenceSample(2.0, pay + [0, 0, d.node_offset_m], np.zeros(3), np.zeros(3), pay.copy())
    az = d.azimuth_rad
    radial = np.stack([np.cos(az), np.sin(az), np.zeros(6)], axis=1)
    tangent = np.stack([-np.sin(az), np.cos(az), np.zeros(6)], axis=1)
    x = pay + (d.radius_m[:, None] + 0.3) * radial + (hh + d.vertical_m + d.hook_below_m)[:, None] * [0, 0, 1.0]
    v = 0.2 * tangent
    f = -3.0 * radial + [0.0, 0.0, -12.0]
    forces = []
    for i, c in enumerate(ctrls):
        nbs = [Neighbour(j, x[j], v[j]) for j in range(6) if j != i]
        out = c.compute(Observation(2.0, x[i], v[i], nbs, pay.copy(), np.zeros(3), f[i], True), ref)
        forces.append(out.terms["m_eff"] * (out.terms["a_unsaturated"] - ref.q0_acc_m_s2))
    forces = np.array(forces)
    assert np.linalg.norm(forces[:, :2].sum(axis=0)) < 1e-9
    assert np.all(forces[:, :2] @ [1, 0] != 0.0) or np.all(np.linalg.norm(forces[:, :2], axis=1) > 0.1)
    inward = -np.einsum("ij,ij->i", forces[:, :2], radial[:, :2])
    assert np.all(inward > 0.1)                                         # pushed out: pulled back in
    rot = np.einsum("ij,ij->i", forces[:, :2], tangent[:, :2])
    assert np.allclose(inward, inward[0], rtol=1e-9) and np.allclose(rot, rot[0], rtol=1e-9, atol=1e-12)


def test_parameters_written_after_construction_take_effect():
    m = make_mission(n=5, mass_kg=6.0)
    steps = list(_random_steps(controller(m, 1), np.random.default_rng(3), 150))
    plain, blind, weak, soft = (controller(m, 1) for _ in range(4))
    blind.params["range_m"] = 0.5                                       # neighbours out of range
    weak.params["max_thrust_n"] *= 0.6                                  # less thrust
    soft.gains["k_i"] = 0.0
    used = [0, 0, 0, 0]
    n_sat = [0, 0, 0, 0]
    for o, r in steps:
        for k, c in enumerate((plain, blind, weak, soft)):
            t = c.compute(o, r).terms
            used[k] += t["neighbours_used"]
            n_sat[k] += t["saturated"]
            assert k != 3 or np.all(t["spring_robot"] == 0.0)
    assert used[0] > 100 and used[1] == 0 and n_sat[2] > n_sat[0] + 10


def test_nominal_tension_schedule_matches_the_design():
    m = make_mission(n=4, robots_list=[{}, {}, {"attached": False}, {}],
                     events=[{"type": "release", "t_s": 3.0, "robot": 2}, {"type": "join", "t_s": 5.0, "robot": 3}])
    for i in range(4):
        d = build_plan(m, i + 1).design      # each robot's own plan (it knows only its own events)
        c = controller(m, i + 1)
        for t in (-1.0, 0.0, 2.999, 3.0, 4.0, 5.0, 9.0, float("nan")):
            assert c.nominal_tension_n(t) == d.nominal_tension_n(i, t)
    c1, c2, c3 = controller(m, 1), controller(m, 2), controller(m, 3)
    assert c1.nominal_tension_n(4.0) == c1.nominal_tension_n(6.0) == c1.nominal_tension_n(0.0) > 0.0
    assert c2.nominal_tension_n(2.999) > 0.0 and c2.nominal_tension_n(3.0) == 0.0
    assert c3.nominal_tension_n(0.0) == 0.0 and c3.nominal_tension_n(5.0) > 0.0


def test_formation_baseline_consensus_matches_assign_slots():
    """The formation baseline's compiled neighbour part gives assign_slots' numbers: the
    consensus over the assigned neighbours, the others (out of range, beyond the gate) unused."""
    from flightstack.control.baselines import FormationController, assign_slots
    m = make_mission(n=6, sensors={"lidar_range_m": 3.0}, controller={"type": "formation"})
    c = FormationController(m, 2, build_plan(m, 2).design)
    rng = np.random.default_rng(5)
    x = np.array([0.3, -0.2, 4.0])
    n_used = set()
    for _ in range(200):
        nbs = [Neighbour(j, x + (c.d[j] - c.d[c.i]) + rng.normal(0, 0.8, 3), rng.normal(0, 0.3, 3))
               for j in range(6) if j != c.i and rng.random() > 0.2]
        ref = ReferenceSample(0.0, np.array([0, 0, 4.0]) - c.d[c.i], np.zeros(3), np.zeros(3), np.zeros(3))
        out = c.compute(Observation(0.0, x, np.zeros(3), nbs), ref).terms
        near = [n for n in nbs if np.hypot(*(n.position_m[:2] - x[:2])) <= c.range_m]
        want, used = np.zeros(3), 0
        if near:
            rel = np.array([n.position_m for n in near]) - x
            slots, _ = assign_slots(c.i, c.d, rel, c.gains.slot_gate_m)
            ok = slots >= 0
            used = int(ok.sum())
            if used:
                want = c.gains.k_c * (rel[ok] - (c.d[slots[ok]] - c.d[c.i])).sum(axis=0)
        assert out["neighbours_used"] == used and np.allclose(out["consensus"], want, rtol=1e-12, atol=1e-12)
        n_used.add(used)
    assert len(n_used) >= 4          # some out of range or beyond the gate, some all assigned


# ---- golden trajectories: scripted steps, outputs recorded from the law before its rewrite -------
# (tests/golden/dissipative.json; `python tests/test_control.py --record-golden` rewrites it)

GOLDEN = Path(__file__).resolve().parent / "golden" / "dissipative.json"
GOLDEN_RTOL = 1e-9          # relative to each quantity's own scale in the scenario (see _assert_golden)


def _golden_mission(gains=None, **kw):
    return make_mission(n=5, mass_kg=6.0, controller={"gains": gains or {}},
                        events=[{"type": "release", "t_s": 3.0, "robot": 1}], **kw)


def _wiggle(k: int, j: int, amp: float) -> np.ndarray:
    """Deterministic, aperiodic-looking offsets (no RNG: the script is the same on any numpy)."""
    return amp * np.array([math.sin(0.37 * k + 1.3 * j), math.cos(0.23 * k + 0.7 * j), math.sin(0.11 * k + 2.1 * j)])


def golden_scenarios():
    """(name, controller, [(Observation, ReferenceSample), ...]) of the recorded scenarios:
    hanging payload, neighbours appearing/disappearing (held, re-acquired under new ids, a fallen
    and a far robot), saturation, lift-off (0 < beta < 1, payload/force sometimes unknown),
    release (attached -> False at the planned event), and the optional terms (horizontal
    integral, separation) with repeated clocks and a long gap."""
    out = []

    def setup(gains=None, robot=1, **kw):
        m = _golden_mission(gains, **kw)
        c = DissipativeController(m, robot, build_plan(m, robot).design)
        d = c.design
        hh = d.half_height_m
        slots = np.stack([d.radius_m * np.cos(d.azimuth_rad), d.radius_m * np.sin(d.azimuth_rad),
                          hh + d.vertical_m + d.hook_below_m], axis=1)
        return c, d, hh, slots

    def step(c, d, slots, k, t, pay, vel, acc, nb_ids, payload_seen=True, force=(-3.0, 0.5, -12.0),
             attached=True, pay_ref=None, i=0):
        pay = np.asarray(pay, float)
        pay_ref = pay if pay_ref is None else np.asarray(pay_ref, float)
        ref = ReferenceSample(t, pay_ref + [0, 0, d.node_offset_m], np.asarray(vel, float), np.asarray(acc, float),
                              pay_ref.copy())
        nbs = [Neighbour(tid, pay + slots[j] + _wiggle(k, j, 0.08), _wiggle(k + 5, j, 0.2)) for j, tid in nb_ids]
        f = None if force is None else np.asarray(force, float) + _wiggle(k, 7, 1.5)
        o = Observation(t, pay + slots[i] + _wiggle(k, 0, 0.1), _wiggle(k + 3, 0, 0.3), nbs,
                        pay + _wiggle(k, 9, 0.04) if payload_seen else None, np.zeros(3), f, attached)
        return o, ref

    # hanging payload, all neighbours seen, slow carry east
    c, d, hh, slots = setup()
    steps = []
    for k in range(80):
        t = 1.0 + 0.02 * k
        pay = [0.3 * 0.02 * k, 0.0, 3.0]
        steps.append(step(c, d, slots, k, t, pay, [0.3, 0.0, 0.0], [0.05 * math.sin(0.1 * k), 0, 0],
                          [(j, 10 + j) for j in range(1, 5)]))
    out.append(("hanging", c, steps))

    # neighbours appearing / disappearing: held tracks, re-acquired under new ids; a robot fallen
    # below the payload hook and one beyond any cable are no members
    c, d, hh, slots = setup()
    steps = []
    for k in range(90):
        t = 1.0 + 0.05 * k
        pay = [0.0, 0.0, 2.5]
        ids = [(j, 10 * j + (k // 30)) for j in range(1, 5)
               if (k // 6 + j) % 3 != 0 and not (j == 4 and 10 <= k < 70)]     # 4: lost > neighbour_hold_s
        o, r = step(c, d, slots, k, t, pay, [0.0, 0.1, 0.0], [0, 0, 0], ids, payload_seen=k % 4 != 0)
        if 40 <= k < 60:
            o.neighbours.append(Neighbour(90, np.array([0.5, 0.5, 0.3]), np.zeros(3)))          # fallen
            o.neighbours.append(Neighbour(91, np.array([6.0, 0.0, 4.0]), np.zeros(3)))          # far away
        steps.append((o, r))
    out.append(("neighbours_flicker", c, steps))

    # saturation: hard reference accelerations on a weak robot
    c, d, hh, slots = setup(robots_list=[{"thrust_scale": 0.7}, {}, {}, {}, {}])
    steps = []
    for k in range(60):
        t = 1.0 + 0.02 * k
        acc = [8.0 * math.sin(0.3 * k), 6.0 * math.cos(0.2 * k), 12.0 * math.sin(0.5 * k)]
        steps.append(step(c, d, slots, k, t, [0.0, 0.0, 3.0], [0.5, 0.0, 0.2], acc,
                          [(j, 10 + j) for j in range(1, 5)]))
    out.append(("saturation", c, steps))

    # lift-off: the reference payload rises off the ground (beta 0 -> 1); payload and force
    # sometimes unknown
    c, d, hh, slots = setup()
    steps = []
    for k in range(70):
        t = 1.0 + 0.02 * k
        z = hh + max(0.0, 0.01 * (k - 10))
        steps.append(step(c, d, slots, k, t, [0.0, 0.0, z], [0.0, 0.0, 0.5 if k >= 10 else 0.0], [0, 0, 0.1],
                          [(j, 10 + j) for j in range(1, 5)], payload_seen=k % 5 != 2,
                          force=None if k % 7 == 3 else (-2.0, 0.3, -8.0)))
    out.append(("liftoff", c, steps))

    # release: robot 1 opens its hook at the planned t = 3 s (nominal share drops to 0)
    c, d, hh, slots = setup()
    steps = []
    for k in range(60):
        t = 2.4 + 0.02 * k
        steps.append(step(c, d, slots, k, t, [0.0, 0.0, 3.0], [0.0, 0.0, 0.0], [0, 0, 0],
                          [(j, 10 + j) for j in range(1, 5)], attached=t < 3.0,
                          force=(-3.0, 0.5, -12.0) if t < 3.0 else None))
    out.append(("release", c, steps))

    # optional terms on: horizontal integral, separation (neighbours closer than 1.2 x spacing);
    # repeated clocks (dt = 0) and a 0.3 s gap; robot 3 of 5
    c, d, hh, slots = setup({"tau_hor_s": 2.0, "k_sep": 20.0, "sep_fraction": 1.2}, robot=3)
    steps = []
    t = 1.0
    for k in range(60):
        t += 0.0 if k % 9 == 4 else (0.3 if k == 30 else 0.02)
        steps.append(step(c, d, slots, k, t, [0.1, -0.1, 3.0], [0.0, 0.0, 0.0], [0, 0, 0],
                          [(j, 10 + j) for j in (0, 1, 3, 4)], i=2, pay_ref=[0.0, 0.0, 3.05]))
    out.append(("optional_terms", c, steps))
    return out


GOLDEN_KEYS = ("acceleration_m_s2", "virtual_node_m", "spring_nodes", "damping_nodes", "friction", "separation",
               "spring_robot", "damping_robot", "tension_ff", "hold", "a_unsaturated", "centre_shift_m", "k_d",
               "beta", "m_eff", "l_i", "l_i0", "yield_m", "yield_i_m", "tension_n", "tension_nominal_n",
               "neighbours_used", "saturated")


def _golden_row(out) -> dict:
    row = {"acceleration_m_s2": out.acceleration_m_s2, "virtual_node_m": out.virtual_node_m}
    row.update({k: out.terms[k] for k in GOLDEN_KEYS[2:]})
    return {k: np.asarray(v, dtype=float).tolist() for k, v in row.items()}


def record_golden() -> None:
    data = {}
    for name, c, steps in golden_scenarios():
        rows = [_golden_row(c.compute(o, r)) for o, r in steps]
        data[name] = {k: [r[k] for r in rows] for k in GOLDEN_KEYS}
    GOLDEN.parent.mkdir(exist_ok=True)
    txt = json.dumps(data, separators=(",", ":"), default=float)
    GOLDEN.write_text(re.sub(r"-?\d+\.\d{13,}(e-?\d+)?", lambda mt: repr(float(f"{float(mt.group()):.13g}")), txt)
                      + "\n")



def golden_mismatch(rows: list[dict], want: dict, rtol: float = GOLDEN_RTOL) -> list[str]:
    """Keys whose recorded values differ by more than rtol x the quantity's largest magnitude in
    the scenario (floor 1e-3: terms that stay ~0 must stay ~0); flags and counts exactly."""
    bad = []
    for key, w in want.items():
        w = np.asarray(w, dtype=float)
        g = np.asarray([r[key] for r in rows], dtype=float)
        if key in ("neighbours_used", "saturated"):
            ok = np.array_equal(g, w)
        else:
            ok = g.shape == w.shape and bool(np.all(np.abs(g - w) <= rtol * max(float(np.max(np.abs(w))), 1e-3)))
        if not ok:
            bad.append(key)
    return bad


@pytest.mark.parametrize("name", ["hanging", "neighbours_flicker", "saturation", "liftoff", "release",
                                  "optional_terms"])
def test_law_reproduces_the_golden_trajectory(name):
    want = json.loads(GOLDEN.read_text())[name]
    [(_, c, steps)] = [s for s in golden_scenarios() if s[0] == name]
    rows = [_golden_row(c.compute(o, r)) for o, r in steps]
    assert golden_mismatch(rows, want) == []


def test_golden_tolerance_catches_a_small_regression():
    """The tolerance is tight: a 1e-6 relative change of one gain is caught."""
    want = json.loads(GOLDEN.read_text())["hanging"]
    [(_, c, steps)] = [s for s in golden_scenarios() if s[0] == "hanging"]
    c.gains["k_i"] *= 1.0 + 1e-6
    rows = [_golden_row(c.compute(o, r)) for o, r in steps]
    assert "acceleration_m_s2" in golden_mismatch(rows, want)


if __name__ == "__main__" and "--record-golden" in sys.argv:
    record_golden()
