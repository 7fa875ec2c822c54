"""The bank's fused and compiled glue steps against the module-by-module arithmetic they replace,
bit for bit on random inputs (flights must not change with the packing of the kernels)."""
from __future__ import annotations

import numpy as np

from sim.autopilot import offboard_attitude
from sim.autopilot.api import CommandResult, FlightMode, LandedState, OffboardAttitude, OffboardSetpoint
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


class _ModuleByModuleBank(AutopilotBank):
    """The bank's tick as its modules' own methods, one call each (the sequence sim.autopilot.nav_loop
    and inner_loop.tick_step compile into a few calls)."""

    def update(self, t_s, truth):
        self.t_s = float(t_s)
        nav_tick = self._tick % self.nav_every == 0
        self._tick += 1
        self.est.update_att(truth)
        self.commander.check_offboard_loss(self.t_s)
        if nav_tick:
            self.est.update_nav(truth)
            self._module_nav()
        est = self.est
        self.rate_sp_rad_s, self.motor_cmd = self.inner.step(
            est.quat_wxyz, est.body_z, est.rates_rad_s, self.pos_ctl.att_sp, self.tasks.yaw_rate_ff,
            self.pos_ctl.collective, self.commander.stream.att, self._att_on if self._att_on_any else None)
        return self.motor_cmd

    def _module_nav(self):
        est, com, pc, hte, tasks = self.est, self.commander, self.pos_ctl, self.hte, self.tasks
        hte.update(com.flying() & ~com.in_takeoff_ramp() & ~com.ground_contact, est.acc_m_s2[:, 2], pc.thr_sp[:, 2],
                   est.vel_m_s)
        pc.set_hover_thrust(self.hover_thrust)
        com.tick(self.t_s, pc.collective, pc.hover_thrust, pc.vel_sp[:, 2])
        self.navigator.update(self.t_s, self.nav_dt_s, est.pos_m, est.vel_m_s)
        mode_changed = com.take_mode_changed()
        tasks.update(com, mode_changed, est.pos_m, est.yaw_rad, com.in_takeoff_ramp(), self.navigator)
        self.guided.update(tasks, mode_changed, est.pos_m, est.yaw_rad)
        self.manual.update(tasks, est.pos_m, est.yaw_rad)
        att = com.stream.att
        att_on = (att.kind != 0) & (com.mode == int(FlightMode.OFFBOARD))
        if att_on.any():
            tasks.want_takeoff |= att_on & com.armed & (
                att.thrust > self.table["MPC_THR_MIN"] + (pc.hover_thrust - self.table["MPC_THR_MIN"]) * 0.3)
        started = com.start_takeoff(tasks.want_takeoff)
        if started.any():
            hte.reset_variance(started)
        in_ramp = com.in_takeoff_ramp()
        vz_up = pc.takeoff_climb_limit(self.t_s, in_ramp, com.takeoff_t, com.mode == int(FlightMode.TAKEOFF))
        pc.update(est.pos_m, est.vel_m_s, est.acc_m_s2, tasks.pos_sp, tasks.vel_sp, tasks.acc_sp, tasks.yaw_sp,
                  est.body_z, vz_up, in_ramp, com.idle())
        if att_on.any() or self._att_on_any:
            att_on = att_on & ~com.idle()
            pc.reset(att_on)
            offboard_attitude.override_attitude(att, att_on, pc.att_sp, pc.collective, tasks.yaw_rate_ff)
            self._att_on, self._att_on_any = att_on, bool(att_on.any())
        self.att_sp_wxyz, self.thrust_sp = pc.att_sp, pc.collective.copy()


def test_bank_tick_equals_the_modules_one_by_one():
    """AutopilotBank.update (nav_loop's two calls, tick_step) = the modules' methods in order, bit
    for bit over 2.4 s of 6 vehicles: takeoff, an offboard position stream that stops (the
    offboard-loss failsafe inside a fused tick), an attitude-target stream, a reposition, manual
    POSCTL sticks, a landing (ground contact), one left disarmed; the HTE variance as after an
    earlier flight (the takeoff reset shows); truth wandering (seeded) so every estimate and
    filter moves."""
    n, dt = 6, 0.004
    banks = [cls(n, AF, dt, np.random.default_rng(3), np.ones(n), np.full(n, AF.mass_kg), 0.02, 488.0)
             for cls in (AutopilotBank, _ModuleByModuleBank)]
    rng = np.random.default_rng(11)
    pos = np.column_stack([np.arange(n) * 3.0, np.zeros(n), np.zeros(n)])
    for b in banks:
        b.params[1].set("COM_OF_LOSS_T", 0.3)
        b.hte.var[:] = 1e-4          # as after an earlier flight: the takeoff's variance reset shows
        for i in range(n):
            b.params[i].set("MPC_TKO_RAMP_T", 0.4)     # the HTE fuses within the 2.4 s
    lost_at = None
    for k in range(600):
        t = k * dt
        pos[:, 2] = np.where(np.arange(n) < 5, np.minimum(0.004 * max(k - 60, 0), 2.0), 0.0)
        wobble = rng.normal(0.0, 0.02, (n, 3))
        truth = _truth(n, t, pos + wobble, rng)
        for b in banks:
            if k == 1:
                for i in range(5):
                    assert b.arm(i, force=True) == CommandResult.ACCEPTED
                assert b.takeoff(0, 3.0) == CommandResult.ACCEPTED
                assert b.takeoff(3, 2.0) == CommandResult.ACCEPTED
            if k < 200 and k % 10 == 1:
                b.set_offboard_setpoint(1, OffboardSetpoint(position_m=(3.0, 0.0, 1.5)), t)
                b.set_offboard_attitude(2, OffboardAttitude(quaternion_wxyz=(1.0, 0.0, 0.02, 0.0), thrust=0.6), t)
            if k >= 200 and k % 10 == 1:
                b.set_offboard_attitude(2, OffboardAttitude(body_rates_rad_s=(0.1, 0.0, 0.0), thrust=0.5), t)
            if k % 10 == 1:
                b.set_manual_control(4, 300.0, 0.0, 700.0, 100.0, t)
            if k == 25:
                assert b.set_mode(1, FlightMode.OFFBOARD) == CommandResult.ACCEPTED
                assert b.set_mode(2, FlightMode.OFFBOARD) == CommandResult.ACCEPTED
                assert b.set_mode(4, FlightMode.POSCTL) == CommandResult.ACCEPTED
            if k == 300:
                assert b.reposition(3, (9.0, 2.0, float("nan"))) == CommandResult.ACCEPTED
            if k == 400:
                assert b.land(0) == CommandResult.ACCEPTED
        cmd, ref = (b.update(t, truth) for b in banks)
        np.testing.assert_array_equal(cmd, ref)
        for name in _COMMANDER_STATE:                  # every array the navigation kernels write in place
            np.testing.assert_array_equal(getattr(banks[0].commander, name), getattr(banks[1].commander, name),
                                          err_msg=f"{name} at tick {k}")
        if lost_at is None and banks[0].failsafe[1]:
            lost_at = k
    a, r = banks
    for get in (lambda b: b.mode, lambda b: b.armed, lambda b: b.landed_state, lambda b: b.failsafe,
                lambda b: b.commander.takeoff_latched, lambda b: b.hte.hover_thrust, lambda b: b.hte.var,
                lambda b: b.pos_ctl.vel_int, lambda b: b.tasks.pos_sp, lambda b: b.tasks.yaw_sp, lambda b: b.att_sp_wxyz,
                lambda b: b.thrust_sp, lambda b: b.rate_sp_rad_s, lambda b: b.guided.line.sp):
        np.testing.assert_array_equal(get(a), get(r))
    # the scenario went where it should (so the equality covers those paths)
    # the last setpoint at tick 191 + COM_OF_LOSS_T 0.3 s: tick 266, one without navigation (266 % 3)
    assert lost_at == 266 and a.nav_every == 3 and a.mode[1] == int(FlightMode.LOITER)
    assert a.mode[2] == int(FlightMode.OFFBOARD) and a._att_on_any
    assert a.mode[4] == int(FlightMode.POSCTL) and a.guided.goto_on[3]
    assert a.commander.takeoff_latched[[0, 2, 3]].all() and a.armed[4] and not a.armed[5]
    assert a.mode[0] == int(FlightMode.LAND) and a.commander.ground_contact[0]   # the HTE stopped fusing there
    assert (a.hte.hover_thrust[:4] != a.hte.hover_thrust[5]).all()     # fused away from the prior (vehicle 5's)


_COMMANDER_STATE = ("armed", "landed_state", "mode", "takeoff_latched", "takeoff_t", "has_flown", "ground_t",
                    "_land_cond_since", "ground_contact", "takeoff_target", "hold_pos", "land_xy", "mode_changed")


def _truth(n, t, pos, rng):
    from sim.state import WorldState
    z = np.zeros((n, 3))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)) + np.column_stack([rng.normal(0.0, 0.01, (n, 3)), z[:, 0]])
    return WorldState(t_s=t, robot_pos_m=pos, robot_vel_m_s=rng.normal(0.0, 0.05, (n, 3)), robot_quat_xyzw=q,
                      robot_omega_rad_s=rng.normal(0.0, 0.05, (n, 3)), robot_accel_m_s2=rng.normal(0.0, 0.1, (n, 3)),
                      hook_pos_m=pos.copy(), payload_pos_m=np.zeros(3), payload_vel_m_s=np.zeros(3),
                      payload_quat_xyzw=np.array([0, 0, 0, 1.0]), tension_n=np.zeros(n), attached=np.zeros(n, bool),
                      wind_m_s=z.copy(), rotor_speed_rad_s=np.zeros((n, 4)))
