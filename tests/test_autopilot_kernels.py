"""The bank's fused and compiled glue steps against the module-by-module arithmetic they replace,
bit for bit on random inputs (flights must not change with the packing of the kernels)."""
from __future__ import annotations

import numpy as np

from sim.autopilot.api import LandedState
from sim.autopilot.attitude_control import AttitudeControl
from sim.autopilot.bank import AutopilotBank
from sim.autopilot.mixer import Mixer
from sim.autopilot.offboard_attitude import ATTITUDE, RATES
from sim.autopilot.position_control import hover_thrust_shift
from sim.autopilot.hover_thrust_estimator import G_M_S2
from sim.autopilot.rate_control import RateControl
from tests.autopilot_sim import AF

N = 64
ON_GROUND, IN_AIR = int(LandedState.ON_GROUND), int(LandedState.IN_AIR)


def _rand_quat(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_inner_step_equals_attitude_then_rate_then_mixer():
    """InnerLoop.step (one compiled call) = AttitudeControl.update -> RATES targets in place ->
    RateControl.update -> Mixer.update with the commander's idle mask, over 6 ticks (integrators,
    the D term's previous gyro and the anti-windup flags carry over)."""
    rng = np.random.default_rng(7)
    scale = rng.uniform(0.7, 1.4, N)
    bank = AutopilotBank(N, AF, 0.004, np.random.default_rng(0), scale, np.full(N, AF.mass_kg), 0.02, 488.0)
    com, stream = bank.commander, bank.commander.stream.att
    ref_att, ref_rate, ref_mix = AttitudeControl(N, bank.table), RateControl(N, 0.004, bank.table), Mixer(N, AF, scale)
    for tick in range(6):
        com.armed[:] = rng.uniform(size=N) < 0.8
        com.landed_state[:] = np.where(rng.uniform(size=N) < 0.3, ON_GROUND, IN_AIR)
        com.takeoff_latched[:] = rng.uniform(size=N) < 0.5
        stream.kind[:] = rng.choice([0, ATTITUDE, RATES], N)
        stream.rates[:] = rng.uniform(-3.0, 3.0, (N, 3))
        att_on = rng.uniform(size=N) < 0.5 if tick % 2 else None
        q = _rand_quat(rng, N)
        bz = np.column_stack([2 * (q[:, 1] * q[:, 3] + q[:, 0] * q[:, 2]), 2 * (q[:, 2] * q[:, 3] - q[:, 0] * q[:, 1]),
                              1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2)])
        q_sp, gyro = _rand_quat(rng, N), rng.uniform(-4.0, 4.0, (N, 3))
        ff = np.where(rng.uniform(size=N) < 0.3, np.nan, rng.uniform(-1.0, 1.0, N))
        collective = rng.uniform(-0.1, 1.2, N)

        rate_sp, cmd = bank.inner.step(q, bz, gyro, q_sp, ff, collective, stream, att_on)

        idle = ~com.armed | ((com.landed_state == ON_GROUND) & ~com.takeoff_latched)
        want = ref_att.update(q, bz, q_sp, ff).copy()
        if att_on is not None:
            rt = att_on & (stream.kind == RATES)
            want[rt] = stream.rates[rt]
            assert rt.any()
        torque = ref_rate.update(gyro, want, idle, ref_mix.sat_pos, ref_mix.sat_neg)
        u = ref_mix.update(collective, torque, com.armed, idle)
        np.testing.assert_array_equal(rate_sp, want)
        np.testing.assert_array_equal(bank.rate_ctl.torque_sp, torque)
        np.testing.assert_array_equal(bank.rate_ctl.integral, ref_rate.integral)
        np.testing.assert_array_equal(cmd, u)
        np.testing.assert_array_equal(bank.mixer.sat_pos, ref_mix.sat_pos)
        np.testing.assert_array_equal(bank.mixer.sat_neg, ref_mix.sat_neg)
        np.testing.assert_array_equal(bank.mixer.torque_achieved, ref_mix.torque_achieved)
        assert np.all(cmd[~com.armed] == 0.0) and np.any(cmd[com.armed & ~idle] > bank.mixer.u_min)
        np.testing.assert_array_equal(com.idle(), idle)


def test_hover_thrust_shift_equals_the_numpy_rule():
    """The integrator shift when the hover thrust changes (NaN entries too): PX4's full bumpless
    move, so the thrust of the last acceleration setpoint (a_z + shift + g) * new equals
    (a_z + g) * old; nothing moves when every hover thrust is unchanged."""
    rng = np.random.default_rng(3)
    old = rng.uniform(0.2, 0.7, N)
    new = old * rng.uniform(0.9, 1.1, N)
    new[::7] = old[::7]
    acc = rng.uniform(-3.0, 3.0, (N, 3))
    vi = rng.uniform(-2.0, 2.0, (N, 3))
    vi[5, 2], acc[9, 2] = np.nan, np.nan
    shift = (acc[:, 2] + G_M_S2) * old / new - G_M_S2 - acc[:, 2]
    want = vi.copy()
    want[:, 2] = vi[:, 2] + shift
    got = vi.copy()
    hover_thrust_shift(new, old, acc, got)
    np.testing.assert_array_equal(got, want)
    ok = np.isfinite(got[:, 2])
    np.testing.assert_allclose(((acc[:, 2] + got[:, 2] - vi[:, 2] + G_M_S2) * new)[ok],
                               ((acc[:, 2] + G_M_S2) * old)[ok], rtol=1e-12)
    assert np.isnan(got[5, 2]) and np.isnan(got[9, 2]) and np.count_nonzero(got[:, 2] != vi[:, 2]) > N // 2
    same = vi.copy()
    hover_thrust_shift(old.copy(), old, acc, same)
    np.testing.assert_array_equal(same, vi)


def test_commander_masks_and_takeoff_trigger_equal_the_numpy_rules():
    rng = np.random.default_rng(5)
    bank = AutopilotBank(N, AF, 0.004, np.random.default_rng(0), np.ones(N), np.full(N, AF.mass_kg), 0.02, 488.0)
    com = bank.commander
    com.armed[:] = rng.uniform(size=N) < 0.7
    com.landed_state[:] = np.where(rng.uniform(size=N) < 0.5, ON_GROUND, IN_AIR)
    com.takeoff_latched[:] = rng.uniform(size=N) < 0.4
    com.takeoff_t[:] = rng.uniform(0.0, 5.0, N)
    com.t_s = 3.0
    ramp = bank.table["MPC_TKO_RAMP_T"]
    np.testing.assert_array_equal(com.flying(), com.armed & (com.landed_state != ON_GROUND))
    np.testing.assert_array_equal(com.in_takeoff_ramp(), com.takeoff_latched & (3.0 - com.takeoff_t < ramp))
    want = rng.uniform(size=N) < 0.5
    start = com.armed & (com.landed_state == ON_GROUND) & want & ~com.takeoff_latched
    latched, t0 = com.takeoff_latched | start, np.where(start, 3.0, com.takeoff_t)
    landed = np.where(start, IN_AIR, com.landed_state)
    got = com.start_takeoff(want)
    assert start.sum() >= 3
    np.testing.assert_array_equal(got, start)
    np.testing.assert_array_equal(com.takeoff_latched, latched)
    np.testing.assert_array_equal(com.takeoff_t, t0)
    np.testing.assert_array_equal(com.landed_state, landed)
    assert np.all(com.has_flown[start]) and np.all(np.isnan(com._land_cond_since[start]))
