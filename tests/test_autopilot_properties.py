"""Properties of each autopilot module's step on random inputs (bounds, priorities, limits,
convergence) - what must hold whatever the numbers, unlike the golden trajectory."""
from __future__ import annotations

import math

import numpy as np

from sim.autopilot.attitude_control import AttitudeControl
from sim.autopilot.hover_thrust_estimator import G_M_S2, HOVER_MAX, HOVER_MIN, HoverThrustEstimator
from sim.autopilot.mixer import Mixer
from sim.autopilot.params import ParamTable
from sim.autopilot.position_control import PositionControl, thrust_to_attitude
from sim.autopilot.rate_control import RateControl
from tests.autopilot_sim import AF, quat

N = 2000


def _rand_quat(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_mixer_bounds_thrust_never_raised_and_roll_pitch_priority():
    rng = np.random.default_rng(1)
    mx = Mixer(N, AF, rng.uniform(0.7, 1.5, N))
    c, tq = rng.uniform(-0.1, 1.3, N), rng.uniform(-1.0, 1.0, (N, 3))
    armed, idle = rng.uniform(size=N) < 0.9, rng.uniform(size=N) < 0.1
    u = mx.update(c, tq, armed, idle)
    on = armed
    assert np.all(u[~on] == 0.0)
    assert np.all((u[on] >= mx.u_min) & (u[on] <= 1.0))
    np.testing.assert_allclose(mx.thrust_achieved, u.mean(axis=1), rtol=1e-12)
    # thrust is only ever reduced: where no motor sits on the idle floor, mean <= demand
    free = on & ~idle & (u.min(axis=1) > mx.u_min + 1e-12)
    assert free.sum() > 100 and np.all(mx.thrust_achieved[free] <= c[free] + 1e-12)
    # idle rows: zero thrust demand -> any torque is all that moves the motors off idle
    assert np.all(mx.thrust_achieved[on & idle] <= 0.5)
    # saturation flags say exactly where the achieved torque falls short of the demand
    short = mx.torque_achieved < tq - 1e-3
    np.testing.assert_array_equal(mx.sat_pos, on[:, None] & short)
    assert mx.sat_pos[on].any() and mx.sat_neg[on].any()

    # roll/pitch are delivered exactly while thrust gives way (full thrust asked, no yaw) ...
    c = rng.uniform(0.3, 1.3, N)
    tq = np.column_stack([rng.uniform(-0.2, 0.2, (N, 2)), np.zeros(N)])
    mx.update(c, tq, np.ones(N, bool), np.zeros(N, bool))
    np.testing.assert_allclose(mx.torque_achieved[:, :2], tq[:, :2], atol=1e-9)
    assert np.any(mx.thrust_achieved < c - 0.1)
    # ... and yaw is cut before them: the roll/pitch shortfall never exceeds the yaw shortfall
    c = rng.uniform(0.3, 0.7, N)
    tq = np.column_stack([rng.uniform(-0.2, 0.2, (N, 2)), rng.uniform(-1.0, 1.0, N)])
    mx.update(c, tq, np.ones(N, bool), np.zeros(N, bool))
    err = np.abs(mx.torque_achieved - tq)
    assert np.all(err[:, :2].max(axis=1) <= err[:, 2] + 1e-9)
    assert np.mean(err[:, 2] > 1e-3) > 0.1                      # yaw really was cut in many rows


def test_attitude_control_rates_within_limits_and_zero_at_zero_error():
    rng = np.random.default_rng(2)
    t = ParamTable(N)
    t["MC_YAW_WEIGHT"][:] = rng.uniform(0.0, 1.0, N)
    t["MC_ROLLRATE_MAX"][:] = rng.uniform(30.0, 300.0, N)
    att = AttitudeControl(N, t)
    q, q_sp = quat.canonical(_rand_quat(rng, N)), _rand_quat(rng, N)
    ff = np.where(rng.uniform(size=N) < 0.2, np.nan, rng.uniform(-3, 3, N))
    rate = att.update(q, quat.body_z(q), q_sp, ff)
    lim = np.radians(np.stack([t["MC_ROLLRATE_MAX"], t["MC_PITCHRATE_MAX"], t["MC_YAWRATE_MAX"]], axis=1))
    assert np.all(np.abs(rate) <= lim + 1e-12) and np.isfinite(rate).all()
    assert np.any(np.abs(rate[:, 0]) >= lim[:, 0] - 1e-12)      # the clamp was reached
    rate = att.update(q, quat.body_z(q), q, np.zeros(N))        # no error, no feed-forward
    np.testing.assert_allclose(rate, 0.0, atol=1e-7)
    # a small roll error about body x gives a roll rate of 2 * error/2 * MC_ROLL_P, same sign
    d = 0.02
    q_sp = quat.mul(q, np.tile([math.cos(d / 2), math.sin(d / 2), 0.0, 0.0], (N, 1)))
    rate = att.update(q, quat.body_z(q), q_sp, np.zeros(N))
    np.testing.assert_allclose(rate[:, 0], 2 * math.sin(d / 2) * t["MC_ROLL_P"], rtol=1e-3)


def test_rate_control_bounded_torque_and_integrator_reset_when_idle():
    rng = np.random.default_rng(3)
    t = ParamTable(N)
    rc = RateControl(N, 0.004, t)
    ilim = np.stack([t["MC_RR_INT_LIM"], t["MC_PR_INT_LIM"], t["MC_YR_INT_LIM"]], axis=1)
    no = np.zeros((N, 3), bool)
    idle = np.zeros(N, bool)
    rate_sp = rng.normal(0, 3, (N, 3))                          # a persistent error per vehicle
    for k in range(200):
        rate = rng.normal(0, 0.5, (N, 3))
        idle = rng.uniform(size=N) < 0.1 if k == 199 else idle
        tq = rc.update(rate, rate_sp, idle, no, no)
        assert np.all(np.abs(tq) <= 1.0) and np.all(np.abs(rc.integral) <= ilim + 1e-15)
    assert np.any(np.abs(rc.integral) >= ilim - 1e-12)          # the integrator limit was reached
    assert np.all(tq[idle] == 0.0) and np.all(rc.integral[idle] == 0.0)
    # saturated towards +: a positive error does not wind the integrator further; saturated
    # only towards -: the same error integrates
    before = rc.integral.copy()
    sat = np.ones((N, 3), bool)
    rc.update(np.zeros((N, 3)), np.full((N, 3), 1.0), np.zeros(N, bool), sat, no)
    np.testing.assert_array_equal(rc.integral, before)
    rc.update(np.zeros((N, 3)), np.full((N, 3), 1.0), np.zeros(N, bool), no, sat)
    assert np.all(rc.integral >= before) and np.mean(rc.integral > before) > 0.5


def test_position_control_tilt_thrust_and_velocity_limits():
    rng = np.random.default_rng(4)
    t = ParamTable(N)
    t["MPC_TILTMAX_AIR"][:] = rng.uniform(10.0, 60.0, N)
    t["MPC_XY_VEL_MAX"][:] = rng.uniform(0.5, 5.0, N)
    pc = PositionControl(N, 0.012, t, rng.uniform(0.2, 0.7, N))
    pos, vel, acc = rng.uniform(-5, 5, (N, 3)), rng.uniform(-3, 3, (N, 3)), rng.uniform(-3, 3, (N, 3))
    pos_sp = rng.uniform(-50, 50, (N, 3))
    pos_sp[: N // 4] = np.nan                                    # some acceleration / velocity only
    vel_ff = np.where(rng.uniform(size=(N, 3)) < 0.5, np.nan, rng.uniform(-4, 4, (N, 3)))
    acc_ff = np.where(rng.uniform(size=(N, 3)) < 0.5, np.nan, rng.uniform(-40, 40, (N, 3)))
    idle = rng.uniform(size=N) < 0.1
    bz = quat.body_z(_rand_quat(rng, N))
    no = np.zeros(N, bool)
    pc.update(pos, vel, acc, pos_sp, vel_ff, acc_ff, rng.uniform(-3, 3, N), bz, t["MPC_Z_VEL_MAX_UP"], no, idle)
    thr = pc.thr_sp
    tilt = np.degrees(np.arctan2(np.linalg.norm(thr[:, :2], axis=1), thr[:, 2]))
    # the tilt cap holds unless the thrust saturates (PX4: vertical priority, MPC_THR_XY_MARG
    # kept for horizontal, may then tilt further)
    fly = ~idle & (np.linalg.norm(thr, axis=1) < t["MPC_THR_MAX"] - 1e-9)
    assert fly.sum() > N // 2
    assert np.all(tilt[fly] <= t["MPC_TILTMAX_AIR"][fly] + 1e-9)
    assert np.any(tilt[fly] >= t["MPC_TILTMAX_AIR"][fly] - 1e-9)  # the cap was reached
    assert np.all(np.linalg.norm(thr, axis=1) <= t["MPC_THR_MAX"] + 1e-12)
    np.testing.assert_allclose(pc.collective, np.linalg.norm(thr, axis=1), rtol=1e-12)
    vxy = np.linalg.norm(pc.vel_sp[:, :2], axis=1)
    ok = ~np.isnan(vxy)
    assert np.all(vxy[ok] <= t["MPC_XY_VEL_MAX"][ok] + 1e-9) and np.any(np.isnan(pc.vel_sp))
    assert np.all(pc.vel_sp[:, 2][~np.isnan(pc.vel_sp[:, 2])] <= t["MPC_Z_VEL_MAX_UP"][0] + 1e-12)
    assert np.all(thr[idle] == 0.0)
    np.testing.assert_allclose(quat.body_z(pc.att_sp[idle]), bz[idle], atol=1e-9)   # idle: attitude kept
    assert np.all(pc.vel_int[idle] == 0.0)


def test_thrust_to_attitude_aligns_body_z_and_heading():
    rng = np.random.default_rng(5)
    thr = rng.standard_normal((N, 3))
    thr[:5] = 0.0
    yaw = rng.uniform(-math.pi, math.pi, N)
    q = thrust_to_attitude(thr, yaw)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert np.all(q[:, 0] >= 0.0)
    unit = thr[5:] / np.linalg.norm(thr[5:], axis=1, keepdims=True)
    np.testing.assert_allclose(quat.body_z(q[5:]), unit, atol=1e-9)
    np.testing.assert_allclose(quat.body_z(q[:5]), np.tile([0, 0, 1.0], (5, 1)), atol=1e-12)   # no thrust: level
    level = thrust_to_attitude(np.tile([0, 0, 0.4], (N, 1)), yaw)
    np.testing.assert_allclose(np.cos(quat.yaw(level) - yaw), 1.0, atol=1e-9)


def test_hte_stays_bounded_converges_and_holds_when_not_flying():
    rng = np.random.default_rng(6)
    n = 200
    t = ParamTable(n)
    true_h = rng.uniform(0.2, 0.7, n)
    # PX4's filter: the prior within HTE_HT_ERR_INIT (0.1) of the truth, the wild samples not on
    # the first step (there the lagged thrust is still ~0 and the gate wide): a prior off by
    # 0.3-0.5 or a 60 m/s^2 outlier fused first is learned back only at the ~8 s pace of its
    # process noise, as on PX4.
    hte = HoverThrustEstimator(n, 0.012, t, true_h + rng.uniform(-0.1, 0.1, n), AF.motor_time_constant_s)
    h0 = hte.hover_thrust.copy()
    fly = np.arange(n) >= 20
    for k in range(800):
        thr = rng.uniform(0.15, 0.8, n) if k < 50 else np.full(n, 0.45)
        acc = G_M_S2 * hte.thrust_lagged / true_h - G_M_S2 + rng.normal(0.0, 0.3, n)
        if k % 97 == 96:
            acc = acc + rng.normal(0.0, 60.0, n)                # wild samples
        hte.update(fly, acc, thr, np.zeros((n, 3)))
        assert np.all((hte.hover_thrust >= HOVER_MIN) & (hte.hover_thrust <= HOVER_MAX))
    np.testing.assert_array_equal(hte.hover_thrust[~fly], h0[~fly])          # not flying: untouched
    np.testing.assert_allclose(hte.hover_thrust[fly], true_h[fly], rtol=0.03)
    assert np.all(hte.valid[fly]) and np.all(hte.innovation[~fly] == 0.0)
