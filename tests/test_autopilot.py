"""Autopilot unit tests and closed-loop flights on a small vectorised 6-DOF test integrator
(motor lag, thrust k_f w^2, yaw torque k_m w^2, rigid body, flat ground), independent of
sim/world.py so the loops can be checked on their own."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.autopilot.api import CommandResult, FlightMode, LandedState, OffboardSetpoint
from sim.autopilot.bank import AutopilotBank
from sim.autopilot.mixer import Mixer
from sim.autopilot.params import PARAM_DEFS, ParamTable
from sim.autopilot.position_control import PositionControl

from tests.autopilot_sim import AF, G, QuadSim, fly, make, quat, takeoff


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
    u = mx.update(c, tq, np.ones(n, bool), np.zeros(n, bool))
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
    armed, busy = np.ones(3, bool), np.zeros(3, bool)
    # Full thrust plus a roll demand: thrust is reduced, roll is delivered.
    u = mx.update(np.array([1.0, 0.5, 0.0]), np.array([[0.3, 0, 0], [0.1, 0, 0.9], [0, 0, 0]]), armed, busy)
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
    u = mx.update(np.array([0.5, 0.5, 0.5]), np.zeros((3, 3)), np.array([True, False, True]), busy)
    assert np.all(u[1] == 0.0) and np.allclose(u[0], 0.5)
    u = mx.update(np.array([0.5, 0.5, 0.5]), np.zeros((3, 3)), armed, np.array([False, True, False]))
    np.testing.assert_allclose(u[1], mx.u_min)                     # idle (landed): idle speed
    assert np.allclose(u[0], 0.5)


def test_attitude_control_prioritises_tilt_over_yaw():
    from sim.autopilot.attitude_control import AttitudeControl
    from sim.autopilot.position_control import thrust_to_attitude
    t = ParamTable(3)
    att = AttitudeControl(3, t)
    q = np.tile([1.0, 0, 0, 0], (3, 1))
    thr = np.array([[math.sin(0.3), 0.0, math.cos(0.3)]] * 3)        # 0.3 rad tilt towards +x
    q_sp = thrust_to_attitude(thr, np.array([0.0, math.pi / 2, 0.0]))
    q_sp[2] = thrust_to_attitude(np.array([[0, 0, 1.0]]), np.array([math.pi / 2]))[0]   # yaw only
    rate = att.update(q, quat.body_z(q), q_sp, np.zeros(3))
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
        est.update_nav(sim.state())
        est.update_att(sim.state())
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


def test_hte_skips_a_non_finite_sample_and_keeps_learning():
    """A NaN acceleration or thrust sample is skipped (as PX4 does): before, one NaN left the
    learned noise and the low-passes NaN and froze the estimate for the rest of the flight."""
    from sim.autopilot.hover_thrust_estimator import G_M_S2, HoverThrustEstimator
    n = 2
    hte = HoverThrustEstimator(n, 0.004, ParamTable(n), np.array([0.3, 0.3]), motor_tau_s=0.0)
    true_h, thrust = 0.36, np.full(n, 0.4)
    rng = np.random.default_rng(1)
    for k in range(2000):
        acc = G_M_S2 * thrust / true_h - G_M_S2 + 0.3 * rng.standard_normal(n)
        th = thrust.copy()
        if k == 100:
            acc[0], th[1] = np.nan, np.nan
        hte.update(np.array([True, True]), acc, th, np.zeros((n, 3)))
    assert np.all(np.isfinite(hte.acc_var)) and np.all(np.isfinite(hte.var))
    np.testing.assert_allclose(hte.hover_thrust, true_h, rtol=0.01)


def test_hte_learns_a_load_step_at_px4s_pace():
    """PX4's filter at its noise floor learns a step of hover thrust slowly: converged at 0.2894
    (the 2.6 kg airframe) for 30 s, then a 5 N pull raises the true value to 0.2894 + 5 / 88.1
    while the vehicle's loop holds it (thrust = the new hover thrust, zero-mean acceleration
    noise 0.3 m/s^2) at the navigation rate (83.3 Hz): 21.6 % of the step is learned after
    2 s and 50.1 % after 6 s; PX4 v1.12 learned the same pull in the same world 22.6 % / 51.3 %
    (docs/PX4.md "Model against firmware"); held to PX4's figures +-20 %. The bias-driven
    variance inflation this filter had before learned all of it within 1 s."""
    from sim.autopilot.hover_thrust_estimator import G_M_S2, HoverThrustEstimator
    dt, h_prior, dh = 0.012, 0.2894, 5.0 / 88.128
    t = ParamTable(1)
    hte = HoverThrustEstimator(1, dt, t, np.array([h_prior]), motor_tau_s=0.0)
    rng = np.random.default_rng(4)
    h_true, h0, share = h_prior, math.nan, {}
    for k in range(int(40.0 / dt)):
        tk = k * dt
        if abs(tk - 30.0) < dt / 2:
            h0, h_true = float(hte.hover_thrust[0]), h_prior + dh
        acc = 0.3 * rng.standard_normal(1)                 # thrust h_true: the vehicle is held
        hte.update(np.array([True]), acc, np.array([h_true]), np.zeros((1, 3)))
        for after in (2.0, 6.0):
            if abs(tk - 30.0 - after) < dt / 2:
                share[after] = (float(hte.hover_thrust[0]) - h0) / dh
    assert abs(h0 - h_prior) < 0.003                      # converged before the step
    assert 0.8 * 0.226 < share[2.0] < 1.2 * 0.226, share
    assert 0.8 * 0.513 < share[6.0] < 1.2 * 0.513, share
    assert hte.valid[0]


# --- position control -------------------------------------------------------------------------

def test_acceleration_to_thrust_and_tilt_limit():
    t = ParamTable(4)
    assert t.set(3, "MPC_TILTMAX_AIR", 20.0)
    pc = PositionControl(4, 0.004, t, np.full(4, 0.3))
    nan = np.full((4, 3), np.nan)
    z = np.zeros((4, 3))
    acc = np.array([[0, 0, 0], [0, 0, 1.0], [50.0, 0, 0], [3.0, -4.0, 0]])
    no = np.zeros(4, bool)
    pc.update(z, z, z, nan, nan, acc, np.zeros(4), np.tile([0, 0, 1.0], (4, 1)), t["MPC_Z_VEL_MAX_UP"], no, no)
    thr = pc.thr_sp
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


def test_batched_estimates_equal_per_vehicle_estimates():
    """bank.estimates() (one call per tick for the sensor suite) holds estimate(i)'s vectors."""
    sim, bank = make(n=3, seed=4, gnss=0.02, imu_noise=True)
    est = bank.estimates()
    for i in range(3):
        e = bank.estimate(i)
        for name in ("position_m", "velocity_m_s", "acceleration_m_s2", "quaternion_wxyz", "body_rates_rad_s"):
            assert getattr(est, name)[i].tobytes() == getattr(e, name).tobytes(), name
    est.position_m[0] = 99.0                        # copies: the bank's own state is untouched
    assert bank.estimate(0).position_m[0] != 99.0


def test_offboard_record_tuple_path_matches_array_path():
    """The plain-float path for tuple setpoints (the MAVLink endpoint's) stores and refuses the
    same as the numpy path (lists / arrays)."""
    from sim.autopilot.commander import OffboardStream
    nan, inf = math.nan, math.inf
    cases = [((1.0, 2.0, -3.0), (nan,) * 3, (0.5, nan, 0.0), 0.3, nan),
             ((nan,) * 3, (nan,) * 3, (nan,) * 3, 1.0, nan),          # nothing linear set: denied
             ((inf, 0.0, 0.0), (nan,) * 3, (nan,) * 3, nan, nan),     # inf: denied
             ((0.0, 0.0, 1.0), (nan,) * 3, (nan,) * 3, -inf, nan),    # inf yaw: denied
             ((0.0, 0.0, 1.0), (1.0, 2.0, 3.0), (nan,) * 3, nan, -inf),
             (("x", 0.0, 1.0), (nan,) * 3, (nan,) * 3, nan, nan)]     # not a number: denied
    for pos, vel, acc, yaw, rate in cases:
        a, b = OffboardStream(1), OffboardStream(1)
        ra = a.record(0, OffboardSetpoint(pos, vel, acc, yaw, rate), 1.0)
        rb = b.record(0, OffboardSetpoint(list(pos), np.array(vel), list(acc), yaw, rate), 1.0)
        assert ra == rb, (pos, yaw, rate)
        for name in ("pos", "vel", "acc", "yaw", "yaw_rate", "t_last", "count"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
