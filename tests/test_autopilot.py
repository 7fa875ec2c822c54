"""Autopilot unit tests and closed-loop flights on a small vectorised 6-DOF test integrator
(motor lag, thrust k_f w^2, yaw torque k_m w^2, rigid body, flat ground), independent of
sim/world.py so the loops can be checked on their own."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.airframe import load_airframe
from sim.autopilot import quat
from sim.autopilot.api import CommandResult, FlightMode, LandedState, OffboardSetpoint
from sim.autopilot.bank import AutopilotBank
from sim.autopilot.mixer import Mixer
from sim.autopilot.params import PARAM_DEFS, ParamTable
from sim.autopilot.position_control import PositionControl
from sim.state import WorldState

AF = load_airframe("quadrotor")
G = 9.81
PHYS_DT = 0.002


class QuadSim:
    """N rigid quadrotors: first-order motor lag on rotor speed, thrust/torque from the
    airframe (same model as sim.rotors), gravity, optional extra carried mass, ground at z=0."""

    def __init__(self, n, thrust_scale=None, mass_kg=None, extra_mass_kg=None):
        self.n = n
        self.scale = np.ones(n) if thrust_scale is None else np.asarray(thrust_scale, float)
        self.mass = np.full(n, AF.mass_kg) if mass_kg is None else np.asarray(mass_kg, float)
        self.extra = np.zeros(n) if extra_mass_kg is None else np.asarray(extra_mass_kg, float)
        self.inertia = np.array(AF.inertia_kg_m2)
        r = AF.rotor_positions_m()
        self.W = np.stack([np.full(4, AF.k_f), AF.k_f * r[:, 1], -AF.k_f * r[:, 0],
                           -AF.rotor_spin_dirs() * AF.k_m], axis=1)   # (4 rotors, [Fz, tx, ty, tz])
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.acc = np.zeros((n, 3))
        self.q = np.tile([1.0, 0, 0, 0], (n, 1))
        self.omega = np.zeros((n, 3))
        self.w = np.zeros((n, 4))
        self.w_cmd = np.zeros((n, 4))
        self.t = 0.0
        self.ext_force = np.zeros((n, 3))

    def set_cmd(self, cmd):
        self.w_cmd = AF.max_rotor_speed_rad_s * np.sqrt(np.clip(cmd, 0, 1))

    def step(self, dt=PHYS_DT):
        self.w += (self.w_cmd - self.w) * (1 - math.exp(-dt / AF.motor_time_constant_s))
        wr = ((self.w ** 2) @ self.W) * self.scale[:, None]
        m = self.mass + self.extra
        f_world = quat.rotate(self.q, np.stack([np.zeros(self.n), np.zeros(self.n), wr[:, 0]], 1))
        f_world[:, 2] -= m * G
        f_world += self.ext_force
        acc = f_world / m[:, None]
        tau = wr[:, 1:]
        iw = self.inertia * self.omega
        dom = (tau - np.cross(self.omega, iw)) / self.inertia
        v_old = self.vel.copy()
        self.vel = self.vel + acc * dt
        self.pos = self.pos + self.vel * dt
        self.omega = self.omega + dom * dt
        self.q = quat.normalize(quat.mul(self.q, quat.small_rotation(self.omega * dt)))
        ground = self.pos[:, 2] <= 0.0
        if np.any(ground):   # flat ground: no penetration, no sliding, stays level
            self.pos[ground, 2] = 0.0
            self.vel[ground] = 0.0
            self.omega[ground] = 0.0
            yaw = quat.yaw(self.q[ground])
            self.q[ground] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], 1)
        self.acc = (self.vel - v_old) / dt
        self.t += dt

    def state(self):
        n = self.n
        z3 = np.zeros((n, 3))
        return WorldState(t_s=self.t, robot_pos_m=self.pos.copy(), robot_vel_m_s=self.vel.copy(),
                          robot_quat_xyzw=self.q[:, [1, 2, 3, 0]].copy(), robot_omega_rad_s=self.omega.copy(),
                          robot_accel_m_s2=self.acc.copy(), hook_pos_m=self.pos.copy(), payload_pos_m=np.zeros(3),
                          payload_vel_m_s=np.zeros(3), payload_quat_xyzw=np.array([0, 0, 0, 1.0]),
                          tension_n=np.zeros(n), attached=np.zeros(n, bool), wind_m_s=z3, rotor_speed_rad_s=self.w.copy())


def make(n=1, seed=0, gnss=0.0, imu_noise=False, **kw):
    sim = QuadSim(n, **kw)
    mass = sim.mass
    bank = AutopilotBank(n, AF, 0.004, np.random.default_rng(seed), sim.scale, mass, gnss, 488.0, imu_noise=imu_noise)
    bank.update(0.0, sim.state())
    return sim, bank


def fly(sim, bank, seconds, each_tick=None):
    """Lockstep: physics at 500 Hz, autopilot at 250 Hz. each_tick(t) runs before each update."""
    for _ in range(int(round(seconds / 0.004))):
        sim.step()
        sim.step()
        if each_tick is not None:
            each_tick(sim.t)
        sim.set_cmd(bank.update(sim.t, sim.state()))


def takeoff(sim, bank, seconds=8.0):
    for i in range(sim.n):
        assert bank.arm(i) == CommandResult.ACCEPTED
        assert bank.takeoff(i, None) == CommandResult.ACCEPTED
    fly(sim, bank, seconds)


# --- parameters ---------------------------------------------------------------------------------

def test_param_defaults_and_range_checks():
    t = ParamTable(2)
    s = t.store(1)
    assert s.get("MPC_TILTMAX_AIR") == 45.0
    assert s.get("MIS_TAKEOFF_ALT") == 2.5
    assert s.get("COM_OF_LOSS_T") == 1.0
    assert s.set("MPC_TILTMAX_AIR", 30.0) is True and s.get("MPC_TILTMAX_AIR") == 30.0
    assert t["MPC_TILTMAX_AIR"][0] == 45.0          # per vehicle
    assert s.set("MPC_TILTMAX_AIR", 95.0) is False and s.get("MPC_TILTMAX_AIR") == 30.0
    assert s.set("MPC_TILTMAX_AIR", float("nan")) is False
    assert s.set("MPC_THR_MIN", 0.01) is False and s.get("MPC_THR_MIN") == pytest.approx(0.12)
    assert s.set("COM_OBL_RC_ACT", 2.5) is False     # integer parameter
    assert s.set("COM_OBL_RC_ACT", 5) is True and s.get("COM_OBL_RC_ACT") == 5
    assert s.set("NOT_A_PARAM", 1.0) is False
    with pytest.raises(KeyError):
        s.get("NOT_A_PARAM")
    names = s.names()
    assert len(names) == len(set(names)) == len(PARAM_DEFS)
    for d in PARAM_DEFS:
        assert d.min <= d.default <= d.max, d.name


# --- mixer ------------------------------------------------------------------------------------

def test_mixer_reproduces_demanded_thrust_and_torque():
    n = 200
    rng = np.random.default_rng(1)
    scale = rng.uniform(0.7, 1.5, n)
    mx = Mixer(n, AF, scale)
    c = rng.uniform(0.3, 0.6, n)
    tq = rng.uniform(-0.15, 0.15, (n, 3))
    u = mx.update(c, tq, np.ones(n, bool))
    assert np.all((u > mx.u_min) & (u < 1.0))
    # Physical wrench from the rotor model equals the demand (thrust c of full, torque tq * scale_nm).
    t_r = AF.k_f * AF.max_rotor_speed_rad_s ** 2 * scale
    r = AF.rotor_positions_m()
    f = u * t_r[:, None]
    thrust = f.sum(1)
    tau = np.stack([f @ r[:, 1], -(f @ r[:, 0]), -(f @ AF.rotor_spin_dirs()) * AF.k_m / AF.k_f], 1)
    np.testing.assert_allclose(thrust, c * 4 * t_r, rtol=1e-12)
    np.testing.assert_allclose(tau, tq * mx.torque_scale_nm, rtol=1e-9, atol=1e-12)
    assert mx.torque_scale_nm[0] == pytest.approx(2 * AF.arm_length_m / math.sqrt(2) * AF.k_f * 900.0 ** 2)
    assert not mx.sat_pos.any() and not mx.sat_neg.any()


def test_mixer_saturation_keeps_roll_pitch_over_thrust_and_yaw():
    mx = Mixer(3, AF, np.ones(3))
    armed = np.ones(3, bool)
    # Full thrust plus a roll demand: thrust is reduced, roll is delivered.
    u = mx.update(np.array([1.0, 0.5, 0.0]), np.array([[0.3, 0, 0], [0.1, 0, 0.9], [0, 0, 0]]), armed)
    assert u.max() <= 1.0 and u.min() >= mx.u_min - 1e-12
    assert mx.torque_achieved[0, 0] == pytest.approx(0.3, abs=1e-9)
    assert mx.thrust_achieved[0] < 0.9
    # Big yaw at mid thrust: roll kept exactly, yaw cut (and flagged), thrust not raised.
    assert mx.torque_achieved[1, 0] == pytest.approx(0.1, abs=1e-9)
    assert mx.torque_achieved[1, 2] < 0.9 and mx.sat_pos[1, 2]
    assert mx.thrust_achieved[1] <= 0.5 + 1e-9
    # Zero thrust armed: idle speed on every motor; disarmed: off.
    np.testing.assert_allclose(u[2], mx.u_min)
    assert mx.u_min == pytest.approx((AF.min_rotor_speed_rad_s / AF.max_rotor_speed_rad_s) ** 2)
    u = mx.update(np.array([0.5, 0.5, 0.5]), np.zeros((3, 3)), np.array([True, False, True]))
    assert np.all(u[1] == 0.0) and np.allclose(u[0], 0.5)


def test_attitude_control_prioritises_tilt_over_yaw():
    from sim.autopilot.attitude_control import AttitudeControl
    from sim.autopilot.position_control import thrust_to_attitude
    t = ParamTable(3)
    att = AttitudeControl(3, t)
    q = np.tile([1.0, 0, 0, 0], (3, 1))
    thr = np.array([[math.sin(0.3), 0.0, math.cos(0.3)]] * 3)        # 0.3 rad tilt towards +x
    q_sp = thrust_to_attitude(thr, np.array([0.0, math.pi / 2, 0.0]))
    q_sp[2] = thrust_to_attitude(np.array([[0, 0, 1.0]]), np.array([math.pi / 2]))[0]   # yaw only
    rate = att.update(q, q_sp, np.zeros(3))
    # Tilt towards +x (ENU) with the nose east needs a positive pitch rate (FLU y).
    assert rate[0, 1] > 0 and abs(rate[0, 0]) < 1e-9 and abs(rate[0, 2]) < 1e-9
    # Adding a 90 deg yaw leaves the tilt part of the rate command as in the tilt-only case.
    np.testing.assert_allclose(np.hypot(rate[1, 0], rate[1, 1]), rate[0, 1], rtol=0.02)
    # Yaw alone: yaw rate with the MC_YAW_WEIGHT-reduced error times MC_YAW_P / weight.
    expected = 2 * math.sin(0.4 * math.pi / 4) * 2.8 / 0.4
    assert rate[2, 2] == pytest.approx(min(expected, math.radians(200.0)), rel=1e-6)
    assert np.all(np.abs(rate) <= np.radians([220.0, 220.0, 200.0]) + 1e-12)
    bz = quat.body_z(q_sp[:2])
    np.testing.assert_allclose(bz, thr[:2], atol=1e-12)                  # thrust axis kept


# --- estimator and hover thrust estimator ---------------------------------------------------------

def test_estimator_noise_matches_gnss_sigma():
    from sim.autopilot.estimator import EstimatorNoise, StateEstimator
    n = 400
    est = StateEstimator(n, 0.004, np.random.default_rng(4), EstimatorNoise.from_gnss(0.05))
    sim = QuadSim(n)
    sim.pos[:, 2] = 3.0
    errs = []
    for k in range(200):
        est.update(sim.state())
        errs.append(est.pos_m - sim.pos)
    e = np.array(errs)
    sd = e.std(axis=(0, 1))
    assert np.all((sd > 0.045) & (sd < 0.056)), sd        # Gauss-Markov 0.05 + white 0.01
    lag1 = np.mean(e[1:] * e[:-1]) / np.mean(e * e)
    assert lag1 > 0.95                                      # correlated (RTK wander), not white
    assert (est.vel_m_s - sim.vel).std() == pytest.approx(0.05, rel=0.1)
    assert quat.yaw(est.quat_wxyz).std() < 0.01


def test_hte_converges_and_gates_outliers():
    from sim.autopilot.hover_thrust_estimator import G_M_S2, HoverThrustEstimator
    n = 3
    t = ParamTable(n)
    hte = HoverThrustEstimator(n, 0.004, t, np.array([0.3, 0.3, 0.6]), motor_tau_s=0.0)
    true_h = np.array([0.45, 0.3, 0.35])
    rng = np.random.default_rng(0)
    thrust = np.full(n, 0.4)
    for k in range(1500):
        acc = G_M_S2 * thrust / true_h - G_M_S2 + 0.3 * rng.standard_normal(n)
        if k == 1000:
            acc[1] += 80.0                                  # one wild sample: rejected by the gate
        hte.update(np.array([True, True, False]), acc, thrust, np.zeros((n, 3)))
    assert hte.hover_thrust[0] == pytest.approx(0.45, rel=0.01)
    assert hte.hover_thrust[1] == pytest.approx(0.30, rel=0.01)
    assert hte.hover_thrust[2] == 0.6                     # not in the air: untouched
    assert hte.valid[0] and hte.valid[1]


# --- position control -------------------------------------------------------------------------

def test_acceleration_to_thrust_and_tilt_limit():
    t = ParamTable(4)
    pc = PositionControl(4, 0.004, t)
    nan = np.full((4, 3), np.nan)
    z = np.zeros((4, 3))
    acc = np.array([[0, 0, 0], [0, 0, 1.0], [50.0, 0, 0], [3.0, -4.0, 0]])
    hover = np.full(4, 0.3)
    tilt = np.radians(np.array([45.0, 45.0, 45.0, 20.0]))
    thr = pc.update(z, z, z, nan, nan, acc, hover, tilt)
    g0 = 9.80665
    np.testing.assert_allclose(thr[0], [0, 0, 0.3], atol=1e-12)
    np.testing.assert_allclose(thr[1], [0, 0, (1.0 + g0) / g0 * 0.3], rtol=1e-12)
    ang = np.degrees(np.arccos(thr[:, 2] / np.linalg.norm(thr, axis=1)))
    assert ang[2] == pytest.approx(45.0, abs=1e-6)        # 50 m/s^2 sideways -> capped at 45 deg
    assert ang[3] == pytest.approx(20.0, abs=1e-6)        # 5 m/s^2 needs 27 deg; capped at 20
    assert ang[0] == 0.0 and ang[1] == 0.0
    assert thr[2, 2] == pytest.approx(0.3, rel=1e-9)      # vertical thrust kept at hover
    assert math.atan2(-thr[3, 1], thr[3, 0]) == pytest.approx(math.atan2(4, 3), abs=1e-9)


# --- commands -----------------------------------------------------------------------------------

def test_offboard_switch_needs_a_live_setpoint_stream():
    sim, bank = make(3)
    sp = OffboardSetpoint(velocity_m_s=(0.0, 0.0, 0.0))
    assert bank.set_mode(0, FlightMode.OFFBOARD) == CommandResult.DENIED        # no stream at all
    # Vehicle 1 streams at 1 Hz (too slow), vehicle 2 at 10 Hz.
    def stream(t):
        k = int(round(t / 0.004))
        if k % 250 == 0:
            bank.set_offboard_setpoint(1, sp, t)
        if k % 25 == 0:
            bank.set_offboard_setpoint(2, sp, t)
    fly(sim, bank, 3.0, stream)
    assert bank.set_mode(1, FlightMode.OFFBOARD) == CommandResult.DENIED
    assert bank.set_mode(2, FlightMode.OFFBOARD) == CommandResult.ACCEPTED
    assert bank.mode[2] == FlightMode.OFFBOARD and bank.mode[1] == FlightMode.MANUAL
    # A stream that stopped 0.6 s ago is not alive any more.
    fly(sim, bank, 0.6)
    assert bank.set_mode(2, FlightMode.LOITER) == CommandResult.ACCEPTED
    assert bank.set_mode(2, FlightMode.OFFBOARD) == CommandResult.DENIED
    # Setpoints with nothing set, or infinite values, are refused and do not count.
    assert bank.set_offboard_setpoint(0, OffboardSetpoint(), 4.0) == CommandResult.DENIED
    assert bank.set_offboard_setpoint(0, OffboardSetpoint(position_m=(math.inf, 0, 0)), 4.0) == CommandResult.DENIED
    assert bank.commander.stream.count[0] == 0


def test_arm_disarm_rules_and_preflight_auto_disarm():
    sim = QuadSim(2)
    bank = AutopilotBank(2, AF, 0.004, np.random.default_rng(0), sim.scale, sim.mass, 0.0, 488.0)
    assert not bank.armable(0) and bank.arm(0) == CommandResult.DENIED       # no estimate yet
    assert bank.takeoff(0, None) == CommandResult.TEMPORARILY_REJECTED
    bank.update(0.0, sim.state())
    assert bank.armable(0) and bank.estimate(0).extras["armable"]
    assert not bank.armed.any() and np.all(bank.landed_state == LandedState.ON_GROUND)
    assert bank.arm(0) == CommandResult.ACCEPTED and bank.armed[0]
    assert bank.arm(0) == CommandResult.ACCEPTED            # already armed: no change
    cmd = bank.update(sim.t, sim.state())
    np.testing.assert_allclose(cmd[0], bank.mixer.u_min)    # armed on the ground in MANUAL: idle
    assert np.all(cmd[1] == 0.0)
    assert bank.disarm(0) == CommandResult.ACCEPTED and not bank.armed[0]
    # Takeoff while disarmed: accepted as a mode switch (PX4), the climb starts on arming.
    assert bank.takeoff(1, 4.0) == CommandResult.ACCEPTED and bank.mode[1] == FlightMode.TAKEOFF
    fly(sim, bank, 0.5)
    assert sim.pos[1, 2] == 0.0
    assert bank.arm(1) == CommandResult.ACCEPTED
    fly(sim, bank, 1.0)            # smooth takeoff: MPC_TKO_RAMP_T ramps the thrust up from idle
    assert sim.pos[1, 2] == 0.0 and bank.landed_state[1] == LandedState.TAKEOFF
    fly(sim, bank, 3.0)
    assert sim.pos[1, 2] > 1.0 and bank.landed_state[1] == LandedState.TAKEOFF
    # A repeated takeoff command while climbing keeps the climb (no restart of the ramp).
    assert bank.takeoff(1, 4.5) == CommandResult.ACCEPTED and not bank.commander.mode_changed[1]
    assert bank.commander.takeoff_target[1, 2] == 4.5
    assert bank.disarm(1) == CommandResult.DENIED and bank.armed[1]      # in the air
    assert "not landed" in bank.commander.last_text[1]
    assert bank.arm(1) == CommandResult.ACCEPTED                         # already armed
    assert bank.set_mode(1, FlightMode.MANUAL) == CommandResult.DENIED   # no RC in the air
    assert bank.set_mode(1, 42) == CommandResult.UNSUPPORTED
    # Vehicle 0 armed and never taking off: auto-disarmed after COM_DISARM_PRFLT.
    bank.params[0].set("COM_DISARM_PRFLT", 1.0)
    assert bank.arm(0) == CommandResult.ACCEPTED
    fly(sim, bank, 0.9)
    assert bank.armed[0]
    fly(sim, bank, 0.2)
    assert not bank.armed[0]


# --- closed-loop flights on the test integrator -----------------------------------------------

@pytest.fixture(scope="module")
def mission():
    """One lockstep flight of four vehicles, recorded once for the tests below:
    0 nominal (then offboard acceleration, setpoint loss, failsafe, land, disarm),
    1 carrying +2 kg (a cable share), 2 strong and heavier (thrust_scale 1.4, +0.5 kg
    counterweight), 3 carrying +2 kg with the HTE off (MPC_USE_HTE=0: the integrator holds it)."""
    sim, bank = make(4, thrust_scale=[1.0, 1.0, 1.4, 1.0],
                     mass_kg=[AF.mass_kg, AF.mass_kg, AF.mass_kg + 0.5, AF.mass_kg],
                     extra_mass_kg=[0.0, 2.0, 0.0, 2.0], gnss=0.02, imu_noise=True, seed=3)
    assert bank.params[3].set("MPC_USE_HTE", 0)
    r = {}
    takeoff(sim, bank, 10.0)
    r["mode_after_takeoff"] = bank.mode.copy()
    r["landed_after_takeoff"] = bank.landed_state.copy()
    z = []
    acc = OffboardSetpoint(acceleration_m_s2=(0.5, 0.0, 0.0))
    st = {"stop_t": math.inf, "lost_t": None}

    def tick(t):
        z.append(sim.pos[:, 2].copy())
        if t < st["stop_t"]:
            bank.set_offboard_setpoint(0, acc, t)
        if st["lost_t"] is None and bank.failsafe[0]:
            st["lost_t"] = t
    fly(sim, bank, 0.2, tick)
    r["v0"] = sim.vel[0].copy()
    r["offboard_result"] = bank.set_mode(0, FlightMode.OFFBOARD)
    fly(sim, bank, 0.5, tick)
    v_half = sim.vel[0, 0]
    fly(sim, bank, 1.5, tick)
    r["dv"] = sim.vel[0] - r["v0"]
    r["acc_slope"] = (sim.vel[0, 0] - v_half) / 1.5
    r["vz_after_acc"] = sim.vel[0, 2]
    r["last_sp_t"] = bank.commander.stream.t_last[0]
    st["stop_t"] = sim.t + 1e-9
    fly(sim, bank, 1.5, tick)
    r["mode_after_loss"], r["failsafe_after_loss"] = int(bank.mode[0]), bool(bank.failsafe[0])
    r["lost_t"] = st["lost_t"]
    r["texts_loss"] = [txt for _, txt in bank.pop_status_text(0)]
    fly(sim, bank, 3.0, tick)
    r["z_hold"] = np.array(z)[:, 1:]
    r["xy_hold"] = sim.pos[1:, :2].copy()
    r["speed_after_brake"] = float(np.linalg.norm(sim.vel[0]))
    r["hover"] = bank.hover_thrust.copy()
    r["true_hover"] = (sim.mass + sim.extra) * G / (AF.max_thrust_n * sim.scale)
    r["vel_int_z"] = bank.pos_ctl.vel_int[:, 2].copy()
    r["land_result"] = bank.land(0)
    vz = []
    fly(sim, bank, 2.5, lambda t: vz.append(sim.vel[0, 2]))
    r["land_vz"] = float(np.mean(vz[-100:]))
    fly(sim, bank, 7.0)
    r["z_end"], r["armed_end"], r["landed_end"] = sim.pos[0, 2], bool(bank.armed[0]), int(bank.landed_state[0])
    r["texts_end"] = [txt for _, txt in bank.pop_status_text(0)]
    r["thr_hover_param"] = bank.table["MPC_THR_HOVER"].copy()
    return r


def test_takeoff_hold_hte_and_cable_share(mission):
    """All take off to MIS_TAKEOFF_ALT and hold it within 0.1 m, the HTE learns each hover
    thrust within 1 % (incl. a +2 kg cable share), so the vertical integrator stays near zero;
    with MPC_USE_HTE=0 the same load is carried by the integrator instead."""
    r = mission
    assert np.all(r["mode_after_takeoff"] == FlightMode.LOITER)
    assert np.all(r["landed_after_takeoff"] == LandedState.IN_AIR)
    err = np.max(np.abs(r["z_hold"] - 2.5), axis=0)
    assert np.all(err[:2] < 0.1), err          # vehicles 1 (+2 kg) and 2 (strong, heavier)
    assert err[2] < 0.3, err                   # HTE off: the slow integrator is still settling
    assert np.max(np.abs(r["xy_hold"])) < 0.1
    np.testing.assert_allclose(r["hover"][:3], r["true_hover"][:3], rtol=0.01)
    assert np.all(np.abs(r["vel_int_z"][:3]) < 0.15), r["vel_int_z"]
    # HTE off: MPC_THR_HOVER (the 2.6 kg prior) is used and the integrator holds ~2 kg worth.
    assert r["hover"][3] == pytest.approx(AF.mass_kg * 9.80665 / AF.max_thrust_n, rel=1e-9)
    expected_int = 9.80665 * (r["true_hover"][3] / r["hover"][3] - 1.0)
    assert r["vel_int_z"][3] == pytest.approx(expected_int, rel=0.1)
    assert r["thr_hover_param"][2] == pytest.approx((AF.mass_kg + 0.5) * 9.80665 / (1.4 * AF.max_thrust_n))


def test_acceleration_setpoint_offboard_loss_failsafe_land_and_disarm(mission):
    r = mission
    assert r["offboard_result"] == CommandResult.ACCEPTED
    # 0.5 m/s^2 east for 2 s -> +1 m/s east within 10 %, nothing else.
    assert r["dv"][0] == pytest.approx(1.0, rel=0.1), r["dv"]
    assert r["acc_slope"] == pytest.approx(0.5, rel=0.05)     # once the tilt is established
    assert abs(r["dv"][1]) < 0.1 and abs(r["vz_after_acc"]) < 0.2
    # Stream stopped: LOITER (COM_OBL_RC_ACT 0 without RC -> Hold) 1 s later, within one tick.
    assert r["mode_after_loss"] == FlightMode.LOITER and r["failsafe_after_loss"]
    assert 1.0 < r["lost_t"] - r["last_sp_t"] <= 1.0 + 0.004 + 1e-9
    assert any("offboard" in t.lower() for t in r["texts_loss"])
    assert r["speed_after_brake"] < 0.1
    # Land: MPC_LAND_SPEED descent, landing detected, auto-disarm after COM_DISARM_LAND.
    assert r["land_result"] == CommandResult.ACCEPTED
    assert r["land_vz"] == pytest.approx(-0.7, abs=0.05)
    assert r["z_end"] == 0.0 and not r["armed_end"] and r["landed_end"] == LandedState.ON_GROUND
    assert "Landing detected" in r["texts_end"] and any("auto disarm" in t for t in r["texts_end"])


def test_offboard_setpoint_kinds_yaw_and_loss_actions():
    """PX4 offboard combinations: position only, velocity only, position + velocity feed-forward
    (a moving point), a yaw setpoint, and an acceleration beyond the tilt limit (MPC_TILTMAX_AIR
    set to 25 deg); then COM_OBL_RC_ACT=4 (land) on one vehicle."""
    sim, bank = make(5, seed=9)
    takeoff(sim, bank, 9.0)
    z0 = 2.5
    bank.params[1].set("COM_OBL_RC_ACT", 4)
    assert bank.params[4].set("MPC_TILTMAX_AIR", 25.0)
    sps = {}

    def stream(t):
        sps[0] = OffboardSetpoint(position_m=(2.0, 1.0, 3.0))
        sps[1] = OffboardSetpoint(velocity_m_s=(0.5, -0.3, 0.0))
        tt = t - t_start
        sps[2] = OffboardSetpoint(position_m=(0.4 * tt, 0.0, z0), velocity_m_s=(0.4, 0.0, 0.0))
        sps[3] = OffboardSetpoint(position_m=(0.0, 0.0, z0), yaw_rad=math.pi / 2)
        sps[4] = OffboardSetpoint(acceleration_m_s2=(20.0, 0.0, 0.0) if t - t_start < 2.0 else (0.0, 0.0, 0.0))
        for i, sp in sps.items():
            bank.set_offboard_setpoint(i, sp, t)
    t_start = sim.t
    fly(sim, bank, 0.2, stream)
    for i in range(5):
        assert bank.set_mode(i, FlightMode.OFFBOARD) == CommandResult.ACCEPTED
    tilt = []

    def stream_and_watch(t):
        stream(t)
        tilt.append(np.degrees(np.arccos(np.clip(quat.body_z(sim.q)[:, 2], -1, 1))))
    fly(sim, bank, 7.0, stream_and_watch)
    tilt = np.array(tilt)
    assert 22.0 < tilt[:, 4].max() < 25.0 + 2.0       # reaches the 25 deg cap, overshoots by < 2 deg
    np.testing.assert_allclose(sim.pos[0], [2.0, 1.0, 3.0], atol=0.05)
    np.testing.assert_allclose(sim.vel[1], [0.5, -0.3, 0.0], atol=0.03)
    assert abs(sim.pos[1, 2] - z0) < 0.2                      # velocity-only: z rate held at 0
    x_ref = 0.4 * (sim.t - t_start)
    assert abs(sim.pos[2, 0] - x_ref) < 0.05 and abs(sim.vel[2, 0] - 0.4) < 0.02   # feed-forward: no lag
    assert quat.yaw(sim.q[3:4])[0] == pytest.approx(math.pi / 2, abs=0.02)
    assert tilt[:, 3].max() < 3.0                              # yawing 90 deg costs almost no tilt
    assert np.linalg.norm(sim.pos[3, :2]) < 0.05
    # Stop all streams: vehicle 1 lands (COM_OBL_RC_ACT=4), the others hold (default).
    fly(sim, bank, 1.1)
    assert bank.mode[1] == FlightMode.LAND and bank.failsafe[1]
    assert np.all(bank.mode[[0, 2, 3, 4]] == FlightMode.LOITER) and np.all(bank.failsafe[[0, 2, 3, 4]])
    assert quat.yaw(sim.q[3:4])[0] == pytest.approx(math.pi / 2, abs=0.02)     # heading kept in hold


def test_lockstep_determinism_and_seed():
    def run(seed):
        sim, bank = make(2, seed=seed, gnss=0.05, imu_noise=True)
        takeoff(sim, bank, 4.0)
        return sim.pos.copy(), bank.hover_thrust.copy()
    a, b, c = run(1), run(1), run(2)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


# --- multi-rate scheduling and the compiled kernels ------------------------------------------

@pytest.mark.parametrize("predict_us, every", [(10000, 3), (8000, 2), (4000, 1)])
def test_navigation_modules_run_at_the_ekf2_rate(predict_us, every):
    """Position control, flight tasks, commander and HTE run every round(EKF2_PREDICT_US / 4 ms)
    ticks (their outputs change only on those ticks, at the rate that implies); the attitude
    and rate loops and the mixer change the motor commands every 250 Hz tick."""
    sim = QuadSim(2)
    bank = AutopilotBank(2, AF, 0.004, np.random.default_rng(5), sim.scale, sim.mass, 0.02, 488.0,
                         imu_noise=True, ekf2_predict_us=predict_us)
    assert bank.nav_every == every and bank.params[0].get("EKF2_PREDICT_US") == predict_us
    bank.update(0.0, sim.state())
    takeoff(sim, bank, 5.0)                                   # in the air, every module active
    ticks, prev, changed_nav, changed_cmd = 500, None, [], []
    k0 = bank._tick
    for k in range(ticks):
        sim.step()
        sim.step()
        cmd = bank.update(sim.t, sim.state()).copy()
        sim.set_cmd(cmd)
        out = (bank.acc_sp_m_s2.copy(), bank.att_sp_wxyz.copy(), bank.est.pos_m.copy(), bank.hte.hover_thrust.copy(),
               cmd)
        if prev is not None:
            changed_nav.append(not all(np.array_equal(a, b) for a, b in zip(out[:4], prev[:4])))
            changed_cmd.append(not np.array_equal(out[4], prev[4]))
        prev = out
    nav_ticks = [(k0 + k) % every == 0 for k in range(1, ticks)]
    assert changed_nav == nav_ticks                           # exactly on its own ticks
    rate_hz = sum(changed_nav) / ((ticks - 1) * 0.004)
    assert rate_hz == pytest.approx(250.0 / every, rel=0.01)
    assert bank.nav_dt_s == pytest.approx(every * 0.004)
    if every == 2:
        assert rate_hz == pytest.approx(1e6 / predict_us, rel=0.01)   # a whole number of ticks
    assert all(changed_cmd)                                   # inner loop: every tick
    with pytest.raises(ValueError):                           # outside PX4's range: refused
        AutopilotBank(1, AF, 0.004, np.random.default_rng(0), np.ones(1), np.ones(1), 0.0, 0.0, ekf2_predict_us=500)


def _rand_quat(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_kernels_match_numpy_reference():
    """Each numba kernel equals its numpy reference class on random inputs within 1e-12."""
    from sim.autopilot import kernels, kernels_nav
    from sim.autopilot.attitude_control import AttitudeControl
    from sim.autopilot.estimator import EstimatorNoise, StateEstimator
    from sim.autopilot.position_control import thrust_to_attitude
    from sim.autopilot.rate_control import RateControl
    rng = np.random.default_rng(11)
    n, tol = 300, dict(rtol=0.0, atol=1e-12)
    t = ParamTable(n)
    t["MC_YAW_WEIGHT"][:] = rng.uniform(0.0, 1.0, n)
    t["MPC_XY_VEL_MAX"][:] = rng.uniform(0.3, 3.0, n)         # exercises constrainXY
    bank = AutopilotBank(n, AF, 0.004, np.random.default_rng(0), rng.uniform(0.7, 1.5, n), np.full(n, 2.6), 0.0, 0.0)
    bank.table = t
    att, yaw_w, lim, kp, ki, kd, ilim = bank._inner_gains()

    # attitude estimate
    truth = QuadSim(n).state()
    truth.robot_quat_xyzw[:] = _rand_quat(rng, n)
    truth.robot_omega_rad_s[:] = rng.standard_normal((n, 3))
    noise = rng.standard_normal((n, 6))
    est = StateEstimator(n, 0.004, rng, EstimatorNoise.from_gnss(0.02))
    est.update_att(truth, noise)
    q, bz, yaw, rates = np.empty((n, 4)), np.empty((n, 3)), np.empty(n), np.empty((n, 3))
    kernels.attitude_estimate(truth.robot_quat_xyzw, truth.robot_omega_rad_s, noise, est.noise.att_white_rad,
                              est.noise.gyro_white_rad_s, q, bz, yaw, rates)
    for a, b in ((q, est.quat_wxyz), (bz, est.body_z), (yaw, est.yaw_rad), (rates, est.rates_rad_s)):
        np.testing.assert_allclose(a, b, **tol)

    # attitude control (random tilts up to 180 deg and yaw errors)
    q_sp = _rand_quat(rng, n)
    q_sp[:20] = q[:20] * np.array([1.0, 1, 1, 1])             # some zero errors
    ff = np.where(rng.uniform(size=n) < 0.2, np.nan, rng.uniform(-1, 1, n))
    ref = AttitudeControl(n, t).update(q, q_sp, ff, bz)
    out = np.empty((n, 3))
    kernels.attitude_control(q, bz, q_sp, ff, att, yaw_w, lim, out)
    np.testing.assert_allclose(out, ref, **tol)

    # rate control with saturation flags and idle vehicles
    rc = RateControl(n, 0.004, t)
    rc.integral = rng.uniform(-0.3, 0.3, (n, 3))
    rc._rate_prev = rng.standard_normal((n, 3))
    rc.sat_pos, rc.sat_neg = rng.uniform(size=(n, 3)) < 0.2, rng.uniform(size=(n, 3)) < 0.2
    idle = rng.uniform(size=n) < 0.1
    integ, prev = rc.integral.copy(), rc._rate_prev.copy()
    rate_sp = rng.uniform(-8, 8, (n, 3))
    torque_ref = np.where(idle[:, None], 0.0, rc.update(rates, rate_sp, idle))
    torque = np.empty((n, 3))
    kernels.rate_control(rates, rate_sp, idle, kp, ki, kd, ilim, 0.004, rc.sat_pos, rc.sat_neg, integ, prev, torque)
    np.testing.assert_allclose(torque, torque_ref, **tol)
    np.testing.assert_allclose(integ, rc.integral, **tol)
    np.testing.assert_array_equal(prev, rates)

    # mixer with saturating demands
    mx = bank.mixer
    coll = rng.uniform(0.02, 1.0, n)
    tq = rng.uniform(-0.6, 0.6, (n, 3))
    armed = rng.uniform(size=n) < 0.9
    u_ref = mx.update(coll, tq, armed)
    ref = (u_ref, mx.thrust_achieved.copy(), mx.torque_achieved.copy(), mx.sat_pos.copy(), mx.sat_neg.copy())
    assert ref[3].any() and ref[4].any()                     # the desaturation really ran
    u, th, ta = np.empty((n, 4)), np.empty(n), np.empty((n, 3))
    sp_, sn_ = np.zeros((n, 3), bool), np.zeros((n, 3), bool)
    t_vec, roll, pitch, yaw_c, b_mat, scale, t_unit, lo, hi = bank._mix_const
    kernels.mixer(coll, tq, armed, t_vec, roll, pitch, yaw_c, b_mat, scale, t_unit, lo, hi, u, th, ta, sp_, sn_)
    for a, b in zip((u, th, ta), ref[:3]):
        np.testing.assert_allclose(a, b, **tol)
    np.testing.assert_array_equal(sp_, ref[3])
    np.testing.assert_array_equal(sn_, ref[4])

    # position control with NaN ("not set") patterns, and thrust -> attitude
    def nanmask(x, frac):
        return np.where(rng.uniform(size=x.shape) < frac, np.nan, x)
    pos, vel, acc = rng.uniform(-5, 5, (n, 3)), rng.uniform(-3, 3, (n, 3)), rng.uniform(-3, 3, (n, 3))
    pos_sp = nanmask(rng.uniform(-6, 6, (n, 3)), 0.3)
    vel_ff = nanmask(rng.uniform(-4, 4, (n, 3)), 0.5)
    acc_ff = nanmask(rng.uniform(-8, 8, (n, 3)), 0.7)
    hover, tilt = rng.uniform(0.2, 0.7, n), np.radians(rng.uniform(20, 60, n))
    vz_up = rng.uniform(0.5, 3.0, n)
    pc = PositionControl(n, 0.012, t)
    pc.vel_int = rng.uniform(-1, 1, (n, 3))
    pc.vel_dot = rng.uniform(-1, 1, (n, 3))
    vi, vd = pc.vel_int.copy(), pc.vel_dot.copy()
    thr_ref = pc.update(pos, vel, acc, pos_sp, vel_ff, acc_ff, hover, tilt, vz_up)
    vs, ac, thr, coll = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n)
    no = np.zeros(n, bool)
    kernels_nav.position_control(pos, vel, acc, pos_sp, vel_ff, acc_ff, hover, tilt, vz_up,
                                 kernels_nav.nav_gains(t, 0.012), 0.012, no, no, vi, vd, vs, ac, thr, coll)
    for a, b in ((vs, pc.vel_sp), (ac, pc.acc_sp), (thr, thr_ref), (coll, pc.collective), (vi, pc.vel_int),
                 (vd, pc.vel_dot)):
        np.testing.assert_allclose(a, b, **tol)
    vxy, vmax = np.linalg.norm(vs[:, :2], axis=1), t["MPC_XY_VEL_MAX"]
    assert np.isnan(vs).any() and np.all(vxy[~np.isnan(vxy)] <= vmax[~np.isnan(vxy)] + 1e-9)   # NaN kept
    assert np.sum(np.abs(vxy - vmax) < 1e-9) > 20                                          # constrainXY ran
    thr_any = rng.standard_normal((n, 3))                     # any direction: all four quaternion branches
    thr_any[:5] = 0.0
    yaw_sp = rng.uniform(-math.pi, math.pi, n)
    q_out = np.empty((n, 4))
    kernels_nav.thrust_to_attitude(thr_any, yaw_sp, q_out)
    np.testing.assert_allclose(q_out, thrust_to_attitude(thr_any, yaw_sp), **tol)

    # hover thrust estimator (some vehicles not in the air, some fast, some outliers)
    from sim.autopilot.hover_thrust_estimator import HOVER_MAX, HOVER_MIN, HoverThrustEstimator
    ref = HoverThrustEstimator(n, 0.012, t, rng.uniform(0.2, 0.6, n), AF.motor_time_constant_s)
    hte = HoverThrustEstimator(n, 0.012, t, ref.hover_thrust, AF.motor_time_constant_s)
    for _ in range(5):
        in_air = rng.uniform(size=n) < 0.8
        acc_z, thr_z = rng.normal(0.0, 2.0, n), rng.uniform(0.0, 0.8, n)
        vel = rng.normal(0.0, 3.0, (n, 3))
        ref.update(in_air, acc_z, thr_z, vel)
        h_new = np.empty(n)
        kernels_nav.hover_thrust_estimator(in_air, acc_z, thr_z, vel, hte._lag_a, hte.dt_s,
                                           t.stack("HTE_HT_NOISE", "HTE_ACC_GATE", "HTE_HT_ERR_INIT", "HTE_VXY_THR",
                                                   "HTE_VZ_THR"), np.array([HOVER_MIN, HOVER_MAX]), hte.hover_thrust,
                                           h_new, hte.thrust_lagged, hte.var, hte.acc_var, hte.resid_mean,
                                           hte.innovation, hte.test_ratio, hte._lp_tau_s)
        hte.hover_thrust = h_new
        for name in ("hover_thrust", "var", "acc_var", "resid_mean", "innovation", "test_ratio", "thrust_lagged"):
            np.testing.assert_allclose(getattr(hte, name), getattr(ref, name), **tol)
    assert np.any(ref.test_ratio >= 1.0) and np.any((ref.test_ratio > 0) & (ref.test_ratio < 1.0))


def test_commander_tick_kernel_matches_numpy_reference():
    """Commander.tick (land detector, takeoff completion, landed state, auto-disarm through a
    kernel) equals the numpy Commander.tick_reference over random states, events included."""
    import copy
    from types import SimpleNamespace
    from sim.autopilot.commander import Commander
    rng = np.random.default_rng(21)
    n = 400
    t = ParamTable(n)
    est = SimpleNamespace(pos_m=np.zeros((n, 3)), vel_m_s=np.zeros((n, 3)), rates_rad_s=np.zeros((n, 3)),
                          initialised=True)
    a = Commander(n, t, est)
    a.armed[:] = rng.uniform(size=n) < 0.8
    a.landed_state[:] = rng.integers(1, 5, n)
    a.mode[:] = rng.integers(0, 5, n)
    a.takeoff_latched[:] = rng.uniform(size=n) < 0.5
    a.has_flown[:] = rng.uniform(size=n) < 0.5
    a.takeoff_t[:] = rng.uniform(-5, 0, n)
    a.takeoff_target[:, 2] = rng.uniform(1, 3, n)
    t["COM_DISARM_PRFLT"][:] = np.where(rng.uniform(size=n) < 0.1, -1.0, 1.0)
    b = copy.deepcopy(a)
    b.est = est
    calm = np.arange(n) < n // 3                             # these sit still at low thrust: they land
    for k in range(120):
        ts = 0.012 * k
        est.pos_m = np.column_stack([np.zeros((n, 2)), a.takeoff_target[:, 2] + rng.normal(0, 0.8, n)])
        est.vel_m_s = rng.normal(0, 0.4, (n, 3)) * np.where(calm, 0.1, 1.0)[:, None]
        est.rates_rad_s = rng.normal(0, 0.2, (n, 3)) * np.where(calm, 0.1, 1.0)[:, None]
        coll, hover = np.where(calm, 0.05, rng.uniform(0, 0.6, n)), rng.uniform(0.3, 0.5, n)
        vsz = np.where(rng.uniform(size=n) < 0.3, rng.uniform(-1.5, 1, n), 0.0) * ~calm
        a.tick(ts, coll, hover, vsz)
        b.tick_reference(ts, coll, hover, vsz)
        for name in ("armed", "landed_state", "mode", "takeoff_latched", "ground_t", "_land_cond_since",
                     "ground_contact", "hold_pos", "mode_changed", "failsafe"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert [list(q) for q in a.status_text] == [list(q) for q in b.status_text]
    events = sum(len(q) for q in a.status_text)
    texts = {txt for q in a.status_text for _, txt in q}
    assert events > 20 and {"Landing detected", "Takeoff complete"} <= texts
    assert any("auto" in x for x in texts)


def test_flight_tasks_kernel_matches_numpy_reference():
    """FlightTasks.update (one kernel) equals FlightTasks.update_reference (numpy) for every
    mode, idle/ramp/mode-change flags and offboard streams with NaN/None parts, over 30 steps."""
    from types import SimpleNamespace
    from sim.autopilot.commander import Commander
    from sim.autopilot.flight_tasks import FlightTasks
    rng = np.random.default_rng(31)
    n = 300
    t = ParamTable(n)
    com = Commander(n, t, SimpleNamespace(initialised=True))
    a, b = FlightTasks(n, 0.012, t), FlightTasks(n, 0.012, t)
    com.hold_pos[:] = rng.normal(0, 3, (n, 3))
    com.takeoff_target[:] = rng.uniform(0, 6, (n, 3))
    com.land_xy[:] = rng.normal(0, 3, (n, 2))
    s = com.stream
    for k in range(30):
        com.mode[:] = rng.integers(0, 6, n)
        com.armed[:] = rng.uniform(size=n) < 0.8
        com.landed_state[:] = rng.integers(1, 5, n)
        com.takeoff_latched[:] = rng.uniform(size=n) < 0.6
        changed = rng.uniform(size=n) < 0.2
        in_ramp = rng.uniform(size=n) < 0.2
        pos, yaw = rng.uniform(0, 6, (n, 3)), rng.uniform(-math.pi, math.pi, n)
        for arr in (s.pos, s.vel, s.acc):
            arr[:] = np.where(rng.uniform(size=(n, 3)) < 0.5, np.nan, rng.normal(0, 2, (n, 3)))
        s.yaw[:] = np.where(rng.uniform(size=n) < 0.5, np.nan, rng.uniform(-4, 4, n))
        s.yaw_rate[:] = np.where(rng.uniform(size=n) < 0.5, np.nan, rng.uniform(-2, 2, n))
        com.mode_changed[:] = changed
        a.update(com, pos, yaw, in_ramp)
        com.mode_changed[:] = changed
        b.update_reference(com, pos, yaw, in_ramp)
        for name in ("pos_sp", "vel_sp", "acc_sp", "yaw_sp", "yaw_rate_ff", "want_takeoff", "tko_ramp_z"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12, err_msg=name)
    assert a.want_takeoff.any() and (a.yaw_rate_ff != 0).any() and np.isnan(a.acc_sp).any()
