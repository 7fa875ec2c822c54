"""World: free fall, hover, URDF/yaml agreement, capability, start layout, contacts and collision
counting, platforms, motor failure, autopilot hook-up, lockstep determinism."""
import dataclasses

import numpy as np
import pybullet as p
import pytest

from mission.loader import parse_mission
from sim.airframe import load_airframe
from sim.bodies import load_quadrotor
from sim.world import World

AF = load_airframe("quadrotor")
G = 9.81


def mission(robots, payload=None, **extra):
    pl = payload or {"mass_kg": 3.0, "start_m": [40.0, 0.0, 0.0]}
    return parse_mission({"name": "w", "payload": pl, "robots": {"list": robots}, **extra})


def test_free_fall_matches_g():
    w = World(mission([{"start_m": [0, 0, 30.0], "attached": False}]), autopilot=None, wind=None)
    z0 = w.state().robot_pos_m[0, 2]
    w.step(50)                                    # 0.1 s: drag still < 0.3 % of weight
    s = w.state()
    w.close()
    t = 50 * w.dt_s
    assert s.robot_accel_m_s2[0, 2] == pytest.approx(-G, rel=0.005)
    assert s.robot_vel_m_s[0, 2] == pytest.approx(-G * t, rel=0.005)
    assert z0 - s.robot_pos_m[0, 2] == pytest.approx(0.5 * G * t * t, rel=0.02)


@pytest.mark.parametrize("scale,cw", [(1.0, 0.0), (0.7, 0.5)])
def test_hover_thrust_equals_weight(scale, cw):
    w = World(mission([{"start_m": [0, 0, 10.0], "attached": False, "thrust_scale": scale,
                        "counterweight_kg": cw}]), autopilot=None, wind=None)
    mass = p.getDynamicsInfo(w.robot_ids[0], -1, physicsClientId=w.client)[0]
    assert mass == pytest.approx(AF.mass_kg + cw)
    cmd = w.hover_command()
    assert cmd[0, 0] == pytest.approx((AF.mass_kg + cw) * G / (4 * scale * AF.k_f * AF.max_rotor_speed_rad_s ** 2))
    w.set_motor_commands(cmd, settle=True)
    w.step(250)
    s = w.state()
    w.close()
    thrust = scale * AF.k_f * np.sum(s.rotor_speed_rad_s[0] ** 2)
    assert thrust == pytest.approx((AF.mass_kg + cw) * G, rel=0.01)
    assert abs(s.robot_accel_m_s2[0, 2]) < 0.01 * G
    assert abs(s.robot_pos_m[0, 2] - 10.0) < 1e-3
    assert np.abs(s.robot_omega_rad_s).max() < 1e-6    # thrust applied at the CoM: no spurious torque


def test_urdf_mass_must_agree_with_yaml():
    cl = p.connect(p.DIRECT)
    try:
        body = load_quadrotor(cl, AF, [0, 0, 1])
        info = p.getDynamicsInfo(body, -1, physicsClientId=cl)
        assert info[0] == AF.mass_kg and np.allclose(info[2], AF.inertia_kg_m2)
        with pytest.raises(ValueError, match="disagree"):
            load_quadrotor(cl, dataclasses.replace(AF, mass_kg=3.1), [0, 0, 1])
        with pytest.raises(ValueError, match="disagree"):
            load_quadrotor(cl, dataclasses.replace(AF, inertia_kg_m2=(0.05, 0.06, 0.11)), [0, 0, 1])
    finally:
        p.disconnect(cl)


def test_default_start_on_ground_cables_slack():
    m = parse_mission({"name": "ring", "payload": {"mass_kg": 5.0, "size_m": [0.4, 0.4, 0.25]},
                       "robots": {"count": 6, "defaults": {"cable_length_m": 2.02}}})
    w = World(m, autopilot=None, wind=None)
    w.step(250)
    s = w.state()
    w.close()
    assert np.allclose(s.robot_pos_m[:, 2], 0.16, atol=2e-3)          # feet on the ground
    assert s.payload_pos_m[2] == pytest.approx(0.125, abs=2e-3)        # resting on the ground
    assert np.all(s.tension_n == 0.0)
    d = np.linalg.norm(s.hook_pos_m - (s.payload_pos_m + [0, 0, 0.125]), axis=1)
    assert np.all(d < 2.02)
    assert w.collisions == 0


def test_collisions_counted():
    robots = [{"start_m": [0, 0, 3.0], "attached": False}, {"start_m": [1.2, 0, 3.0], "attached": False},
              {"start_m": [5, 0, 0.0], "attached": False}]
    w = World(mission(robots), autopilot=None, wind=None)
    w.hold_robots([0, 1])
    w.hold_robots([1], velocity_m_s=(-1.0, 0.0, 0.0))
    w.step(250)                                 # robot 2 closes in to 0.7 m: inside the prop envelopes
    w.free_robots([0, 1])
    w.step(600)                                 # then both fall 3 m and hit the ground hard
    kinds = sorted(e.kind for e in w.collision_events)
    w.close()
    assert kinds.count("robot-robot") == 1
    assert kinds.count("robot-ground") == 2     # robot 3 just stands on the ground: not counted
    assert w.collisions == 3


def test_platform_top_at_size_z():
    m = mission([{"start_m": [10.0, 0, 7.0], "attached": False}],
                world={"platforms": [{"name": "terrace", "center_xy_m": [10.0, 0.0], "size_m": [4, 4, 5.0]}]})
    w = World(m, autopilot=None, wind=None)
    w.step(1000)
    s = w.state()
    w.close()
    assert s.robot_pos_m[0, 2] == pytest.approx(5.0 + 0.16, abs=3e-3)
    assert w.collision_events[0].kind == "robot-platform"


def test_motor_failure_upsets_hover():
    w = World(mission([{"start_m": [0, 0, 20.0], "attached": False}]), autopilot=None, wind=None)
    w.set_motor_commands(w.hover_command(), settle=True)
    w.fail_motor(0, 1)
    w.step(100)
    s = w.state()
    w.close()
    assert s.rotor_speed_rad_s[0, 0] < 0.1 * s.rotor_speed_rad_s[0, 1]
    assert s.robot_accel_m_s2[0, 2] < -0.15 * G                         # lost a quarter of the lift
    assert np.abs(s.robot_omega_rad_s[0]).max() > 0.5                   # and tumbles


class CountingAutopilot:
    def __init__(self, cmd):
        self.cmd, self.calls = cmd, []

    def update(self, t_s, truth):
        self.calls.append(t_s)
        return self.cmd


def test_injected_autopilot_runs_at_its_rate():
    m = mission([{"start_m": [0, 0, 5.0], "attached": False}])
    w = World(m, autopilot=None, wind=None)
    ap = CountingAutopilot(w.hover_command())
    w.close()
    w = World(m, autopilot=ap, wind=None)
    w.step(100)
    w.close()
    assert len(ap.calls) == 50                                        # 250 Hz under 500 Hz physics
    assert ap.calls[1] - ap.calls[0] == pytest.approx(1 / 250)
    assert w.t_s == pytest.approx(0.2)


def _run(seed):
    m = parse_mission({"name": "det", "payload": {"mass_kg": 4.0, "size_m": [0.3, 0.3, 0.2]},
                       "robots": {"count": 4, "ring_radius_m": 1.0, "defaults": {"cable_length_m": 1.6}},
                       "world": {"wind": {"speed_m_s": 4.0, "turbulence": "moderate"}}})
    w = World(m, seed=seed, autopilot=None)
    cmd = w.hover_command(extra_mass_kg=1.2) * np.array([1.0, 1.0, 1.02, 0.98])
    w.set_motor_commands(cmd)
    w.step(750)
    s = w.state()
    w.close()
    return s


def test_determinism_same_seed_bit_identical():
    a, b = _run(3), _run(3)
    for f in dataclasses.fields(a):
        x, y = np.asarray(getattr(a, f.name)), np.asarray(getattr(b, f.name))
        assert np.array_equal(x, y), f.name
    assert a.payload_pos_m[2] > 0.2                                   # something actually happened
    try:
        import sim.wind  # noqa: F401
    except ModuleNotFoundError:
        return
    c = _run(4)
    assert not np.array_equal(a.robot_pos_m, c.robot_pos_m)          # seed drives the turbulence


def test_airframe_yaml_is_validated(tmp_path, monkeypatch):
    import sim.airframe as airframe_mod
    good = (airframe_mod.URDF_DIR / "quadrotor.yaml").read_text()
    (tmp_path / "bad.yaml").write_text(good.replace("k_f:", "kf:"))
    (tmp_path / "neg.yaml").write_text(good.replace("mass_kg: 2.6", "mass_kg: -1"))
    monkeypatch.setattr(airframe_mod, "URDF_DIR", tmp_path)
    with pytest.raises(ValueError, match="missing \\['k_f'\\], unknown \\['kf'\\]"):
        airframe_mod.load_airframe.__wrapped__("bad")
    with pytest.raises(ValueError, match="> 0"):
        airframe_mod.load_airframe.__wrapped__("neg")
    with pytest.raises(ValueError, match="unknown airframe"):
        airframe_mod.load_airframe.__wrapped__("nothere")
