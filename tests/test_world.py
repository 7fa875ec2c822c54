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


def test_state_reports_which_robots_have_a_rotor_commanded_at_full():
    """thrust_saturated (the report's truth): some rotor's command clipped at 1, not merely high."""
    w = World(mission([{"start_m": [0, 0, 10.0], "attached": False},
                       {"start_m": [3, 0, 10.0], "attached": False},
                       {"start_m": [6, 0, 10.0], "attached": False}]), autopilot=None, wind=None)
    w.set_motor_commands(np.array([[0.5, 0.5, 1.0, 0.5], [0.99, 0.99, 0.99, 0.99], [0.5, 1.7, 0.5, 0.5]]))
    s = w.state()
    w.close()
    assert s.thrust_saturated.tolist() == [True, False, True]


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


class RecordingAutopilot:
    """Keeps copies of what it is given (the tick state is the world's buffer, reused)."""

    def __init__(self, cmd):
        self.cmd, self.seen, self.given = cmd, [], []

    def update(self, t_s, truth):
        self.given.append(truth)
        self.seen.append((t_s, truth.t_s, truth.robot_pos_m.copy(), truth.robot_vel_m_s.copy(),
                          truth.robot_accel_m_s2.copy(), truth.tension_n.copy(), truth.payload_pos_m.copy()))
        return self.cmd


def test_autopilot_tick_state_equals_state_and_reuses_one_buffer():
    m = mission([{"start_m": [0, 0, 2.9], "cable_length_m": 2.7}],
                payload={"mass_kg": 1.0, "start_m": [0.0, 0.0, 0.0]})
    w = World(m, autopilot=None, wind=None)
    cmd = w.hover_command(extra_mass_kg=0.5)
    w.close()
    ap = RecordingAutopilot(cmd)
    w = World(m, autopilot=ap, wind=None)
    expected = []
    for _ in range(40):
        if w._k % w.ap_every == 0:
            s = w.state()
            expected.append((s.t_s, s.robot_pos_m, s.robot_vel_m_s, s.robot_accel_m_s2, s.tension_n, s.payload_pos_m))
        w.step(1)
    w.close()
    assert len(ap.seen) == len(expected) == 20
    assert all(g is ap.given[0] for g in ap.given)              # one persistent buffer, no allocation per tick
    assert max(float(np.abs(e[3]).max()) for e in expected) > 1.0   # it moves: not a comparison of constants
    for (t_call, t_state, pos, vel, acc, ten, pay), (t_s, pos2, vel2, acc2, ten2, pay2) in zip(ap.seen, expected):
        assert t_call == t_state == t_s
        for a, b in ((pos, pos2), (vel, vel2), (acc, acc2), (ten, ten2), (pay, pay2)):
            np.testing.assert_array_equal(a, b)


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


def _random_quats(rng, m):
    q = rng.normal(size=(m, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _rel_close(a, b, rtol=1e-12):
    """Equal to within rtol of the array's magnitude (elementwise relative fails near 0)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(np.abs(b).max(), 1e-300)
    assert np.abs(a - b).max() <= rtol * scale, (np.abs(a - b).max(), scale)


@pytest.mark.parametrize("n", [1, 6, 37])
def test_fused_kernels_match_reference_formulation(n):
    """forces_kernel / drag_kernel / state_kernel against the straightforward numpy formulation
    (RotorBank.step, DragModel.body_force, CableSet.forces, textbook quaternion matrix), on random
    states with slack, taut, released and held cables, to 1e-12 relative."""
    from sim.aero import DragModel
    from sim.cables import CableSet
    from sim.rotors import RotorBank
    from sim.world import drag_kernel, forces_kernel, state_kernel
    rng = np.random.default_rng(n)
    dt = 0.002
    S = np.zeros((n + 1, 13))
    S[:, 0:3] = rng.uniform(-3, 3, (n + 1, 3))
    S[:n, 2] += 2.5
    S[:, 3:7] = _random_quats(rng, n + 1)
    S[:, 7:13] = rng.normal(0, 2, (n + 1, 6))
    S_prev = S + rng.normal(0, 0.01, S.shape)
    x, y, z, w = S[:, 3:7].T                    # textbook (x, y, z, w) -> R
    R_ref = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                      np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                      np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)
    scale = rng.uniform(0.7, 1.3, n)
    rot_a, rot_b = RotorBank(AF, n, dt, scale), RotorBank(AF, n, dt, scale)
    rot_a.speed_rad_s[:] = rot_b.speed_rad_s[:] = rng.uniform(0, AF.max_rotor_speed_rad_s, (n, 4))
    rot_a.set_commands(rng.uniform(-0.2, 1.2, (n, 4)))
    rot_b.cmd_speed_rad_s[:] = rot_a.cmd_speed_rad_s
    payload = parse_mission({"name": "k", "payload": {"mass_kg": 4.0, "size_m": [0.5, 0.4, 0.3]},
                             "robots": {"count": 1}}).payload
    dm = DragModel(AF, n, payload)
    wind = rng.normal(0, 3, (n + 1, 3))
    hook_r = np.asarray(AF.cable_attach_offset_m, float)
    anchor = rng.uniform(-0.2, 0.2, (n, 3))
    hook = S[:n, 0:3] + np.einsum("nij,j->ni", R_ref[:n], hook_r)
    end = S[n, 0:3] + anchor @ R_ref[n].T
    dist = np.linalg.norm(end - hook, axis=1)
    lengths = dist * rng.uniform(0.98, 1.02, n)             # about half taut, half slack
    attached = rng.uniform(size=n) > 0.2
    mass = np.full(n, AF.mass_kg)
    cab_a, cab_b = (CableSet(lengths, mass, 4.0, dt, attached) for _ in range(2))
    prev = dist + rng.normal(0, 2e-3, n)
    for cab in (cab_a, cab_b):
        cab._dist_prev[:] = prev
        cab._have_prev = True
    held = rng.uniform(size=n) < 0.2
    held_fz = mass * G

    # reference
    v_air_b = np.einsum("nji,nj->ni", R_ref, S[:, 7:10] - wind)
    drag_ref = dm.body_force(v_air_b, rot_b.thrust_fraction_sum())
    wrench = rot_b.step()
    f_c = cab_b.forces(hook, end)
    force_ref = np.einsum("nij,nj->ni", R_ref[:n], wrench[:, 0:3] + drag_ref[:n]) + f_c
    torque_ref = np.einsum("nij,nj->ni", R_ref[:n], wrench[:, 3:6]) + np.cross(hook - S[:n, 0:3], f_c)
    force_ref[held] = 0.0
    force_ref[held, 2] = held_fz[held]
    torque_ref[held] = 0.0
    pay_f = R_ref[n] @ drag_ref[n] - f_c.sum(0)
    pay_t = -np.cross(end - S[n, 0:3], f_c).sum(0)

    # kernels
    R = np.empty((n + 1, 3, 3))
    drag = np.empty((n + 1, 3))
    from sim.world import rotations_kernel
    rotations_kernel(S, R)
    drag_kernel(S, R, wind, rot_a.speed_rad_s, scale / rot_a.w_max ** 2, dm.half_rho_cda, dm.rotor_drag_coefficient,
                drag)
    ft, snap = np.empty((n + 1, 2, 3)), np.zeros(n, dtype=bool)
    rp = np.stack([rot_a.scale, held_fz, held.astype(float)])
    nsnap = forces_kernel(S, R, rot_a._w, rot_a.alpha, rot_a.W, rp, drag, hook_r, anchor, cab_a._buf,
                          cab_a.breaking_n, snap, ft)
    force, torque = ft[:, 0], ft[:, 1]
    assert nsnap == 0
    assert 0 < np.count_nonzero(cab_b.tension_n) < n or n == 1
    _rel_close(R, R_ref)
    _rel_close(drag, drag_ref)
    _rel_close(rot_a.speed_rad_s, rot_b.speed_rad_s)
    _rel_close(cab_a.tension_n, cab_b.tension_n)
    _rel_close(cab_a.stretch_m, cab_b.stretch_m)
    _rel_close(force[:n], force_ref)
    _rel_close(torque[:n], torque_ref)
    _rel_close(force[n], pay_f)
    _rel_close(torque[n], pay_t)

    v3, v4, pl = np.empty((6, n, 3)), np.empty((2, n, 4)), np.empty(10)
    state_kernel(S, R, S_prev, hook_r, 1.0 / dt, wind, rot_a.speed_rad_s, v3, v4, pl)
    _rel_close(v3[2], np.einsum("nji,nj->ni", R_ref[:n], S[:n, 10:13]))
    _rel_close(v3[3], (S[:n, 7:10] - S_prev[:n, 7:10]) / dt)
    _rel_close(v3[4], hook)
    assert np.array_equal(v3[0], S[:n, 0:3]) and np.array_equal(v4[0], S[:n, 3:7]) and np.array_equal(pl, S[n, :10])


def test_speed_commands_and_close_pairs_match_numpy():
    from sim.bodies import close_pairs
    from sim.rotors import RotorBank
    rng = np.random.default_rng(5)
    rb = RotorBank(AF, 50, 0.002)
    rb.fail(3, 2)
    cmd = rng.uniform(-0.5, 1.5, (50, 4))
    cmd[0, 0], cmd[1, 1], cmd[2, 2] = np.nan, np.inf, -np.inf
    rb.set_commands(cmd)
    c = np.minimum(np.maximum(np.where(cmd == cmd, cmd, 0.0), 0.0), 1.0)
    c[rb.failed] = 0.0
    assert np.array_equal(rb.cmd_speed_rad_s, rb.w_max * np.sqrt(c))
    pos = rng.uniform(0, 10, (200, 3))
    out = np.empty((200 * 199 // 2, 2), dtype=np.int64)
    k = close_pairs(pos, 1.5, out)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    ref = {(i, j) for i in range(200) for j in range(i + 1, 200) if d[i, j] <= 1.5}
    assert k == len(ref) > 10 and set(map(tuple, out[:k].tolist())) == ref


def test_starts_astride_a_footprint_edge_are_warned():
    import warnings

    from sim.bodies import ROBOT_HALF_WIDTH_M, robot_start_positions
    slab = {"mass_kg": 5.0, "size_m": [4.0, 4.0, 0.3], "start_m": [0.0, 0.0, 0.0]}
    robots = [{"start_m": [2.01, 0.0, 0.0]}, {"start_m": [0.0, 1.0, 0.0]}, {"start_m": [0.0, -2.6, 0.0]}]
    with pytest.warns(UserWarning, match=r"robots \[1\]: start with the edge .* \(centre 0.010 m from it\)"):
        st = robot_start_positions(mission(robots, payload=slab), AF)
    assert st[:, 2] == pytest.approx([0.46, 0.46, 0.16])        # 1 raised onto the edge (it tips), 3 on the ground
    robots[0]["start_m"] = [2.0 - ROBOT_HALF_WIDTH_M - 0.01, 0.0, 0.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        robot_start_positions(mission(robots, payload=slab), AF)
    # the raising uses the same collision-box half width: 0.24 m outside the slab's edge the box
    # (0.23 m) clears it, the robot stands on the ground; 0.22 m outside it stands on the slab
    robots[0]["start_m"] = [2.0 + 0.24, 0.0, 0.0]
    assert robot_start_positions(mission(robots, payload=slab), AF)[0, 2] == pytest.approx(0.16)
    robots[0]["start_m"] = [2.0 + 0.22, 0.0, 0.0]
    with pytest.warns(UserWarning, match=r"robots \[1\]: start with the edge .* \(centre 0.220 m from it\)"):
        assert robot_start_positions(mission(robots, payload=slab), AF)[0, 2] == pytest.approx(0.46)


def _world_without_direct(m, monkeypatch, **kw):
    import sim.bullet_direct as bd
    with monkeypatch.context() as mp:
        mp.setattr(bd, "attach", lambda *a, **k: None)
        return World(m, **kw)


def test_direct_reads_and_forces_fly_the_python_calls_flight(monkeypatch):
    """sim/bullet_direct.py (one state request per body, the forces in multi-entry commands) gives
    the states of pybullet's per-body Python calls bit for bit: robots climbing and turning until
    their cables lift the payload, one held and moved kinematically, one pushed by a scripted
    force, at a size whose forces span two commands (a command holds 256 bodies' force and torque)."""
    import sim.bullet_direct as bd
    xy = [(x, y) for x in np.arange(-9.0, 9.01, 1.0) for y in np.arange(-9.0, 9.01, 1.0) if x * x + y * y <= 90.0][:260]
    robots = [{"start_m": [float(x), float(y), 3.0], "cable_length_m": round(float(np.hypot(np.hypot(x, y), 3.0)) + 0.1, 2)}
              for x, y in xy]
    m = mission(robots, payload={"mass_kg": 100.0})
    worlds = [World(m, autopilot=None), _world_without_direct(m, monkeypatch, autopilot=None)]
    assert worlds[0]._direct is not None and worlds[1]._direct is None
    assert worlds[0]._direct._per_command == 256 and len(robots) + 1 > 256
    for w in worlds:
        cmd = w.hover_command(extra_mass_kg=0.8)
        cmd[:, 0] *= 1.02                                  # a body torque on every robot
        w.set_motor_commands(cmd, settle=True)
        w.set_external_force(3, [0.4, -0.3, 0.2])
        w.hold_robots([7], velocity_m_s=(0.2, 0.0, 0.1))
    for k in range(40):
        for w in worlds:
            w.step(10)
        assert np.array_equal(worlds[0]._S, worlds[1]._S), k
    s = worlds[0].state()
    client = worlds[0].client
    for w in worlds:
        w.close()
    assert np.abs(s.robot_omega_rad_s).max() > 0.1         # turning: the torques arrived
    assert (s.tension_n > 1.0).sum() > 100                 # cables taut
    assert s.payload_pos_m[2] > 0.2                        # lifted
    assert s.robot_pos_m[7, 0] == pytest.approx(xy[7][0] + 0.2 * 0.8, abs=1e-9)   # held, moved
    with pytest.warns(RuntimeWarning, match="not a connected DIRECT client"):
        assert bd.attach(client, [0], 0) is None           # a closed client: None (said why), no crash


def test_direct_path_unavailable_is_said_and_the_python_calls_fly(monkeypatch):
    """The detection is explicit: without the symbols sim/bullet_direct.py relies on (a stripped
    pybullet build) `attach` returns None with a RuntimeWarning naming what is missing, and the
    World flies on pybullet's per-body Python calls the same states as the compiled path."""
    import sim.bullet_direct as bd
    robots = [{"start_m": [1.2 * np.cos(a), 1.2 * np.sin(a), 0.0], "cable_length_m": 1.5}
              for a in np.linspace(0.0, 2 * np.pi, 3, endpoint=False)]
    m = mission(robots, payload={"mass_kg": 0.9, "start_m": [0.0, 0.0, 0.0]})
    fast = World(m, autopilot=None)
    with monkeypatch.context() as mp:
        mp.setattr(bd, "_API", [])
        mp.setattr(bd, "_elf_symbols", lambda path, names: {})
        with pytest.warns(RuntimeWarning, match=r"\['b3CanSubmitCommand', 'sPhysicsClients1'\] not in .*symbol table"):
            slow = World(m, autopilot=None)
        assert isinstance(bd.attach_or_reason(slow.client, slow.body_ids, slow.ground_id), str)
    assert fast._direct is not None and slow._direct is None
    for w in (fast, slow):
        w.set_motor_commands(w.hover_command(extra_mass_kg=0.5) * 1.05, settle=True)
    for k in range(20):
        for w in (fast, slow):
            w.step(5)
        assert np.array_equal(fast._S, slow._S), k
    assert fast.state().robot_pos_m[:, 2].max() > 0.01        # climbing: the forces arrived in both
    for w in (fast, slow):
        w.close()


def test_fused_physics_runs_fly_the_step_by_step_flight(monkeypatch):
    """World.step's compiled runs (bullet_direct.run_kernel: forces, force command, simulation step
    and reads of the steps between two autopilot ticks in one call) give the states of the same
    world stepped one physics step at a time, and of pybullet's own Python calls, bit for bit,
    through a take-off at the autopilot's rate (drag updated every other step) and cables that snap
    inside a run (that step completed in Python, the run goes on)."""
    robots = [{"start_m": [1.2 * np.cos(a), 1.2 * np.sin(a), 0.0], "cable_length_m": 1.5}
              for a in np.linspace(0.0, 2 * np.pi, 6, endpoint=False)]
    m = mission(robots, payload={"mass_kg": 1.2, "start_m": [0.0, 0.0, 0.0]})
    worlds = [World(m, autopilot=None), World(m, autopilot=None), _world_without_direct(m, monkeypatch, autopilot=None)]
    runs = []

    def counted(w):
        fused = w._run
        def run(n_steps):
            runs.append(n_steps)
            return fused(n_steps)
        return run

    def one_by_one(w):
        def run(n_steps):
            for _ in range(n_steps):
                w._step_one()
        return run
    worlds[0]._run = counted(worlds[0])
    worlds[1]._run = one_by_one(worlds[1])
    snaps = []                                             # world 0's snaps: at its step count then
    snap = worlds[0].cables.snap
    worlds[0].cables.snap = lambda mask: (snaps.append(worlds[0]._k), snap(mask))
    for w in worlds:
        w.cables.breaking_n = 20.0                         # the jerks of going taut snap them: robot 1's first
        cmd = w.hover_command(extra_mass_kg=0.4)
        cmd[0] *= 1.31                                     # robot 1 pulls hardest
        w.set_motor_commands(cmd, settle=True)
    for k in range(60):
        for w in worlds:
            w.step(10)
        s0 = worlds[0].state()
        for w in worlds[1:]:
            s = w.state()
            for f in dataclasses.fields(s):
                assert np.array_equal(getattr(s0, f.name), getattr(s, f.name)), (k, f.name)
            assert w._k == worlds[0]._k and w.t_s == worlds[0].t_s
    for w in worlds:
        w.close()
    assert set(runs) == {2} and len(runs) == 60 * 5         # every physics step of world 0 in a 2-step run
    # both ways a run meets a snap: after one step of it done (odd step count) and at its first step
    assert sorted(k % 2 for k in snaps) == [0, 1], snaps
    assert worlds[0].cables.snapped.all() and not s0.attached.any()
