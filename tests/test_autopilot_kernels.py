"""The autopilot's two rates (EKF2_PREDICT_US) and its numba kernels against the numpy
reference formulations."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.autopilot.bank import AutopilotBank
from sim.autopilot.params import ParamTable
from sim.autopilot.position_control import PositionControl
from tests.autopilot_sim import AF, QuadSim, takeoff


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
