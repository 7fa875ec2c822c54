"""Tension-only cables: cannot push, static tensions from geometry, no chatter, no energy gain,
bounded lift-off peak, release/attach - and the rejected p2p-rod alternative pushes."""
import math

import numpy as np
import pybullet as p
import pytest

from mission.loader import parse_mission
from sim.cables import CableSet, make_rod_cable
from sim.world import World

G = 9.81


def ring_mission(n, mass, length, radius, robot_z, payload_z=None, **payload):
    a = 2 * np.pi * np.arange(n) / n
    robots = [{"start_m": [radius * math.cos(t), radius * math.sin(t), robot_z], "cable_length_m": length}
              for t in a]
    pl = {"mass_kg": mass, "size_m": [0.3, 0.3, 0.2], **payload}
    if payload_z is not None:
        pl["start_m"] = [0.0, 0.0, payload_z]
    return parse_mission({"name": "cables", "payload": pl, "robots": {"list": robots}})


def hanging_world(n, mass, length, radius=1.0, robot_z=8.0, extra_drop_m=0.0):
    """n robots pinned on a ring, payload placed where its hook is on the cables' rest lengths."""
    dz = math.sqrt(length ** 2 - radius ** 2)
    hook_z = robot_z - 0.12 - dz   # cables at rest length; they stretch ~1 mm under the load
    m = ring_mission(n, mass, length, radius, robot_z, payload_z=hook_z - 0.1 + extra_drop_m)
    w = World(m, autopilot=None, wind=None)
    w.hold_robots(range(n))
    return w


def test_cable_force_element_cannot_push():
    dt = 0.002
    c = CableSet([2.0, 2.0, 2.0], 2.6, 5.0, dt)
    hooks = np.array([[0.0, 0.0, 1.98], [0.0, 0.0, 2.1], [0.0, 0.0, 2.01]])
    vel = np.array([[0.0, 0.0, 60.0], [0.0, 0.0, 0.0], [0.0, 0.0, -30.0]])  # 1 separating, 3 shortening fast
    c.reset_rate(hooks - vel * dt, np.zeros(3))
    f = c.forces(hooks, np.zeros(3))
    assert np.all(f[0] == 0.0) and c.tension_n[0] == 0.0          # slack: no damper force either
    assert c.tension_n[1] == pytest.approx(c.k_n_m[1] * 0.1 / 1.0 * 1.0, rel=1e-9)  # taut, at rest
    assert f[1][2] == pytest.approx(-c.tension_n[1])               # pulls the robot down to the payload
    assert c.tension_n[2] == 0.0                                    # damper would push: clamped
    c.release(1)
    c.forces(hooks, np.zeros(3))
    assert c.tension_n[1] == 0.0


def _two_bodies_zero_g():
    cl = p.connect(p.DIRECT)
    p.setGravity(0, 0, 0, physicsClientId=cl)
    p.setTimeStep(0.002, physicsClientId=cl)
    box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1] * 3, physicsClientId=cl)
    a = p.createMultiBody(2.6, box, basePosition=[0, 0, 2.0], physicsClientId=cl)
    b = p.createMultiBody(5.0, box, basePosition=[0, 0, 0.0], physicsClientId=cl)
    p.setCollisionFilterPair(a, b, -1, -1, 0, physicsClientId=cl)
    return cl, a, b


def _press_together(cl, a, b, force_fn, steps=150):
    """Drive body a towards b at 1 m/s (ends pressed together); return b's final velocity."""
    for _ in range(steps):
        p.resetBaseVelocity(a, [0, 0, -1.0], [0, 0, 0], physicsClientId=cl)
        if force_fn is not None:
            force_fn()
        p.stepSimulation(physicsClientId=cl)
    return np.array(p.getBaseVelocity(b, physicsClientId=cl)[0])


def test_p2p_rod_pushes_but_tension_only_cable_does_not():
    # Alternative: rod with ball joints (what a bare p2p constraint gives): pressing pushes b away.
    cl, a, b = _two_bodies_zero_g()
    make_rod_cable(cl, a, [0, 0, -0.1], b, [0, 0, 0.1], 1.8)
    v_rod = _press_together(cl, a, b, None)
    p.disconnect(cl)
    assert v_rod[2] < -0.8  # the "cable" pushed the payload along at ~ the pressing speed

    # Chosen construction: tension-only force element, same scene.
    cl, a, b = _two_bodies_zero_g()
    cab = CableSet([1.8], 2.6, 5.0, 0.002)
    peak = [0.0]

    def apply():
        pa = np.array(p.getBasePositionAndOrientation(a, physicsClientId=cl)[0]) + [0, 0, -0.1]
        pb = np.array(p.getBasePositionAndOrientation(b, physicsClientId=cl)[0]) + [0, 0, 0.1]
        f = cab.forces(pa[None], pb)
        peak[0] = max(peak[0], cab.tension_n[0])
        p.applyExternalForce(b, -1, (-f[0]).tolist(), pb.tolist(), p.WORLD_FRAME, physicsClientId=cl)

    v_cable = _press_together(cl, a, b, apply)
    p.disconnect(cl)
    assert np.abs(v_cable).max() < 1e-9
    assert peak[0] == 0.0


@pytest.mark.parametrize("n,mass,length", [(4, 3.0, 1.5), (5, 5.0, 2.02), (10, 8.0, 4.5), (10, 3.0, 1.5)])
def test_symmetric_static_tension_matches_geometry_and_no_chatter(n, mass, length):
    w = hanging_world(n, mass, length)
    w.step(int(1.0 / w.dt_s))
    ts = []
    for _ in range(250):
        w.step(1)
        ts.append(w.state().tension_n)
    ts = np.array(ts)
    s = w.state()
    d = s.payload_pos_m + [0, 0, 0.1] - s.hook_pos_m
    cos_t = np.abs(d[:, 2]) / np.linalg.norm(d, axis=1)
    expected = mass * G / (n * cos_t)
    w.close()
    assert np.allclose(ts.mean(axis=0), expected, rtol=0.02)
    assert ts.min() > 0.5 * expected.min()                      # never slack
    assert (ts.std(axis=0) / ts.mean(axis=0)).max() < 0.01     # no chatter


def _payload_energy(w: World, inertia) -> float:
    s = w.state()
    om = w.payload_omega_rad_s
    m = w.payload_mass_kg
    return (0.5 * m * s.payload_vel_m_s @ s.payload_vel_m_s + 0.5 * om @ (inertia * om)
            + m * G * s.payload_pos_m[2] + w.cables.elastic_energy_j())


@pytest.mark.parametrize("case", ["pendulum", "bounce"])
def test_energy_does_not_grow_with_pinned_robots(case):
    if case == "pendulum":   # one cable, payload swinging 30 deg
        length, ang = 2.0, math.radians(30)
        m = parse_mission({"name": "e", "payload": {"mass_kg": 4.0, "size_m": [0.3, 0.3, 0.2],
                                                    "start_m": [length * math.sin(ang), 0, 8 - 0.12 - length * math.cos(ang) - 0.1]},
                           "robots": {"list": [{"start_m": [0, 0, 8.0], "cable_length_m": length}]}})
        w = World(m, autopilot=None, wind=None)
        w.hold_robots([0])
    else:                    # four cables, payload dropped 5 cm: slack/taut cycles
        w = hanging_world(4, 5.0, 2.0, extra_drop_m=0.05)
    inertia = np.array(p.getDynamicsInfo(w.payload_id, -1, physicsClientId=w.client)[2])
    e0 = _payload_energy(w, inertia)
    es = []
    for _ in range(1500):
        w.step(1)
        es.append(_payload_energy(w, inertia))
    w.close()
    es = np.array(es) - e0
    scale = 5.0 * G * 0.3  # J: order of the swinging / bouncing energy
    assert es.max() < 1e-3 * scale      # never above the start energy (tiny integrator wiggle)
    assert es[-100:].mean() <= 0.0      # and dissipated overall


def test_liftoff_from_slack_peak_tension_bounded():
    n, mass, length, radius, v = 4, 5.0, 2.0, 1.0, 1.0
    m = ring_mission(n, mass, length, radius, robot_z=0.16 + 1.5)
    w = World(m, autopilot=None, wind=None)
    w.hold_robots(range(n), velocity_m_s=(0.0, 0.0, v))        # robots climb at 1 m/s
    peak, t_taut = 0.0, None
    for _ in range(int(2.5 / w.dt_s)):
        w.step(1)
        t = w.state().tension_n
        if t_taut is None and t.max() > 0:
            t_taut = w.t_s
        peak = max(peak, t.max())
    s = w.state()
    w.close()
    dz = math.sqrt(length ** 2 - radius ** 2)
    cos_t = dz / length
    k = 2.5e4 / length
    omega = math.sqrt(n * k * cos_t ** 2 / mass)                 # vertical mode of the payload on n cables
    bound = mass * G * (1 + v * omega / G) / (n * cos_t)
    assert t_taut is not None and s.payload_pos_m[2] > 0.5       # it lifted
    assert peak < bound
    assert peak > 0.5 * bound                                     # the bound is not vacuous


def test_release_zero_next_step_and_others_readjust():
    n, mass = 4, 4.0
    w = hanging_world(n, mass, 2.0)
    w.step(500)
    before = w.state().tension_n
    w.release_cable(1)
    w.step(1)
    after1 = w.state().tension_n
    assert after1[1] == 0.0 and not w.state().attached[1]
    w.step(1500)
    s = w.state()
    d = s.payload_pos_m + [0, 0, 0.1] - s.hook_pos_m
    vert = np.sum(s.tension_n * np.abs(d[:, 2]) / np.linalg.norm(d, axis=1))
    w.close()
    assert s.tension_n[1] == 0.0
    assert vert == pytest.approx(mass * G, rel=0.05)              # the other three carry it
    # pinned robots cannot move, so the load goes to the cables that can hold it: the pair
    # 0-2 across the payload takes it all (cable 3 ends up exactly at rest length).
    assert s.tension_n[[0, 2]] == pytest.approx(before[[0, 2]] * 2.0, rel=0.03)
    assert s.tension_n[3] < 0.05 * before[3]


def test_attach_joining_robot():
    m = ring_mission(4, 4.0, 2.0, 1.0, 8.0, payload_z=8 - 0.12 - math.sqrt(3) - 0.1)
    m.robots.items[3].attached = False
    w = World(m, autopilot=None, wind=None)
    w.hold_robots(range(4))
    w.step(400)
    assert w.state().tension_n[3] == 0.0
    assert w.cable_span_m(3) <= 2.0 * 1.01            # within reach (1 % tolerance)
    assert w.attach_cable(3) is True
    w.hold_robots([3], velocity_m_s=(0.0, 0.0, 0.25))  # the joining robot climbs until taut
    w.step(400)
    s = w.state()
    w.close()
    assert s.attached[3] and s.tension_n[3] > 1.0


def test_a_cable_that_does_not_reach_is_not_hooked():
    """Hooking a 2 m cord across 2.6 m would start it 0.6 m stretched (~7 kN, beyond the 2 kN
    breaking load): the world refuses, the cable stays off and carries nothing."""
    m = ring_mission(4, 4.0, 2.0, 1.0, 8.0, payload_z=8 - 0.12 - math.sqrt(3) - 0.1)
    m.robots.items[3].attached = False
    w = World(m, autopilot=None, wind=None)
    w.hold_robots(range(3))
    w.hold_robots([3], velocity_m_s=(0.0, 0.0, 1.0))        # robot 4 climbs away: 0.6 m out of reach
    w.step(300)
    span = w.cable_span_m(3)
    assert span > 2.3
    assert w.attach_cable(3) is False
    w.step(10)
    s = w.state()
    w.close()
    assert not s.attached[3] and s.tension_n[3] == 0.0 and not w.cables.snapped[3]


def test_sphere_payload_hangs_from_its_top():
    n, mass, length, r = 3, 4.0, 2.0, 0.2
    dz = math.sqrt(length ** 2 - 1.0)
    m = ring_mission(n, mass, length, 1.0, 8.0, payload_z=8 - 0.12 - dz - r, shape="sphere", radius_m=r)
    w = World(m, autopilot=None, wind=None)
    w.hold_robots(range(n))
    w.step(500)
    s = w.state()
    w.close()
    hook = s.payload_pos_m + [0, 0, r]
    d = hook - s.hook_pos_m
    cos_t = np.abs(d[:, 2]) / np.linalg.norm(d, axis=1)
    assert np.allclose(s.tension_n, mass * G / (n * cos_t), rtol=0.02)
    assert np.allclose(np.linalg.norm(d, axis=1), length, atol=5e-3)


def test_wide_slab_gets_one_anchor_per_cable():
    # 4 robots above the corners of a 3 m x 3 m slab, vertical 2 m cables: each carries a quarter.
    mass, length = 8.0, 2.0
    corners = [(1.4, 1.4), (-1.4, 1.4), (-1.4, -1.4), (1.4, -1.4)]
    robots = [{"start_m": [x, y, 0.25 + 0.25 + length + 0.12], "cable_length_m": length} for x, y in corners]
    m = parse_mission({"name": "slab", "payload": {"mass_kg": mass, "size_m": [3.0, 3.0, 0.5], "start_m": [0, 0, 0.25]},
                       "robots": {"list": robots}})
    w = World(m, autopilot=None, wind=None)
    w.hold_robots(range(4))
    w.hold_robots(range(4), velocity_m_s=(0, 0, 0.2))
    w.step(750)                                   # climb 0.3 m: the slab lifts level
    w.hold_robots(range(4))
    w.step(750)
    s = w.state()
    w.close()
    assert s.payload_pos_m[2] > 0.3
    assert np.allclose(s.tension_n, mass * G / 4, rtol=0.02)
    tilt = 2 * math.asin(min(1.0, math.hypot(s.payload_quat_xyzw[0], s.payload_quat_xyzw[1])))
    assert tilt < math.radians(0.5)


def test_overloaded_cable_snaps_and_stays_released():
    dt = 0.002
    c = CableSet([2.0, 2.0], 2.6, 5.0, dt, breaking_n=1000.0)
    hooks = np.array([[0.0, 0.0, 2.05], [0.0, 0.0, 2.2]])   # 50 mm -> 625 N, 200 mm -> 2500 N
    c.reset_rate(hooks, np.zeros(3))
    c.forces(hooks, np.zeros(3))
    assert c.tension_n[0] == pytest.approx(c.k_n_m[0] * 0.05)
    assert c.tension_n[1] == 0.0 and c.snapped[1] and not c.attached[1]
    c.forces(hooks, np.zeros(3))
    assert c.tension_n[1] == 0.0 and c.tension_n[0] > 0
