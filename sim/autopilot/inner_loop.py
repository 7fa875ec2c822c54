"""The autopilot's every-tick chain as one compiled call: attitude control -> offboard body-rate
targets -> rate control -> mixer, for all vehicles (`inner_step`); on the ticks without
navigation the attitude estimate and the offboard-loss test come first in the same call
(`tick_step`).

Each stage is its own module's kernel (`attitude_control.attitude_control`,
`rate_control.rate_control`, `mixer.mix`, the idle mask `commander.idle_mask`), compiled into
this one call: at 250 Hz the chain paid three dispatches (each typing 8-18 arguments), three
Python wrappers and a numpy idle mask per tick; now one dispatch. The modules keep their state
and constants (read here through their attributes); this module holds only the wiring.
"""
from __future__ import annotations

import numpy as np

from protocol.jit_cache import refresh_if_stale
from sim.autopilot import attitude_control as _att_mod, commander as _com_mod, estimator as _est_mod, jit
from sim.autopilot import mixer as _mix_mod
from sim.autopilot import rate_control as _rate_mod
from sim.autopilot.attitude_control import AttitudeControl, attitude_control
from sim.autopilot.commander import Commander, idle_mask, offboard_lost
from sim.autopilot.estimator import attitude_estimate
from sim.autopilot.jit import njit
from sim.autopilot.mixer import Mixer, mix
from sim.autopilot.offboard_attitude import RATES, AttitudeStream
from sim.autopilot.rate_control import RateControl, rate_control

refresh_if_stale(__file__, jit.__file__, _att_mod.__file__, _com_mod.__file__, _est_mod.__file__, _mix_mod.__file__,
                 _rate_mod.__file__)


class InnerLoop:
    """Wires the bank's attitude control, rate control, mixer and commander into `inner_step`.
    Outputs of the last step: the modules' own (`att.rate_sp`, `rate.torque_sp`,
    `mixer.motor_cmd`, the mixer's achieved wrench and saturation flags)."""

    def __init__(self, att: AttitudeControl, rate: RateControl, mixer: Mixer, commander: Commander):
        self.att, self.rate, self.mixer, self.com = att, rate, mixer, commander
        n = att.n
        self._idle = np.zeros(n, dtype=bool)
        self._no_targets = np.zeros(n, dtype=bool)

    def step(self, q_wxyz: np.ndarray, body_z: np.ndarray, gyro_rad_s: np.ndarray, att_sp_wxyz: np.ndarray,
             yaw_rate_ff: np.ndarray, collective: np.ndarray, stream: AttitudeStream,
             att_on: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """One tick. att_on (N,) bool: vehicles on an offboard attitude / rate target (None: none),
        whose RATES targets replace the attitude controller's output. Returns (body-rate
        setpoint (N, 3), motor commands (N, 4)), fresh arrays."""
        args = self.args(q_wxyz, body_z, gyro_rad_s, att_sp_wxyz, yaw_rate_ff, collective, stream, att_on)
        inner_step(*args)
        return self.publish(args)

    def args(self, q_wxyz: np.ndarray, body_z: np.ndarray, gyro_rad_s: np.ndarray, att_sp_wxyz: np.ndarray,
             yaw_rate_ff: np.ndarray, collective: np.ndarray, stream: AttitudeStream,
             att_on: np.ndarray | None) -> tuple:
        """`inner_step`'s arguments for `step`'s inputs, with fresh output arrays (`publish` them
        once the step has run)."""
        att, rc, mx, com = self.att, self.rate, self.mixer, self.com
        targets = self._no_targets if att_on is None else att_on & (stream.kind == RATES)
        gains, yaw_w, lim = att.current_gains()
        kp, ki, kd, ilim = rc.current_gains()
        n = att.n
        return (q_wxyz, body_z, att_sp_wxyz, yaw_rate_ff, gains, yaw_w, lim, targets, stream.rates,
                com.armed, com.landed_state, com.takeoff_latched, self._idle,
                gyro_rad_s, kp, ki, kd, ilim, rc.dt_s, rc.integral, rc.rate_prev,
                collective, *mx.allocation, np.empty((n, 4)), mx.thrust_achieved, mx.torque_achieved, mx.sat_pos,
                mx.sat_neg, np.empty((n, 3)), np.empty((n, 3)))

    def publish(self, args: tuple) -> tuple[np.ndarray, np.ndarray]:
        """The outputs of a step run on `args`: (body-rate setpoint, motor commands)."""
        cmd, rate_sp, torque = args[-7], args[-2], args[-1]
        self.att.rate_sp, self.rate.torque_sp, self.mixer.motor_cmd = rate_sp, torque, cmd
        return rate_sp, cmd


@njit(cache=True)
def tick_step(q_xyzw, omega, noise, att_sigma, gyro_sigma, q_out, bz_out, yaw_out, rates_out,
              check_loss, t_s, t_last, loss_t, mode, lost,
              q, bz, q_sp, yaw_rate_ff, att_gains, yaw_w, rate_lim, targets, target_rates,
              armed, landed_state, takeoff_latched, idle,
              gyro, kp, ki, kd, ilim, dt, integral, rate_prev,
              collective, t_vec, roll, pitch, yaw, b_mat, scale, torque_unit, lo, hi, u_out, thrust_ach, torque_ach,
              sat_pos, sat_neg, rate_sp, torque):
    """An autopilot tick without navigation: the attitude estimate (`estimator.attitude_estimate`),
    the offboard-loss test (`commander.offboard_lost`, where check_loss) and, unless a vehicle
    lost its offboard stream (returns False: the failsafe is Python's, the inner step then runs
    on its own), `inner_step` (q, bz, gyro: the estimate's output arrays)."""
    attitude_estimate(q_xyzw, omega, noise, att_sigma, gyro_sigma, q_out, bz_out, yaw_out, rates_out)
    if check_loss and offboard_lost(t_s, t_last, loss_t, mode, lost) > 0:
        return False
    inner_step(q, bz, q_sp, yaw_rate_ff, att_gains, yaw_w, rate_lim, targets, target_rates,
               armed, landed_state, takeoff_latched, idle,
               gyro, kp, ki, kd, ilim, dt, integral, rate_prev,
               collective, t_vec, roll, pitch, yaw, b_mat, scale, torque_unit, lo, hi, u_out, thrust_ach, torque_ach,
               sat_pos, sat_neg, rate_sp, torque)
    return True


@njit(cache=True)
def inner_step(q, bz, q_sp, yaw_rate_ff, att_gains, yaw_w, rate_lim, targets, target_rates,
               armed, landed_state, takeoff_latched, idle,
               gyro, kp, ki, kd, ilim, dt, integral, rate_prev,
               collective, t_vec, roll, pitch, yaw, b_mat, scale, torque_unit, lo, hi, u_out, thrust_ach, torque_ach, sat_pos, sat_neg,
               rate_sp, torque):
    """attitude_control -> rate targets where `targets` -> idle mask -> rate_control (anti-windup
    on the mixer's previous saturation flags) -> mix; state and outputs written in place."""
    attitude_control(q, bz, q_sp, yaw_rate_ff, att_gains, yaw_w, rate_lim, rate_sp)
    for i in range(targets.shape[0]):
        if targets[i]:
            for k in range(3):
                rate_sp[i, k] = target_rates[i, k]
    idle_mask(armed, landed_state, takeoff_latched, idle)
    rate_control(gyro, rate_sp, idle, kp, ki, kd, ilim, dt, sat_pos, sat_neg, integral, rate_prev, torque)
    mix(collective, torque, armed, idle, t_vec, roll, pitch, yaw, b_mat, scale, torque_unit, lo, hi,
        u_out, thrust_ach, torque_ach, sat_pos, sat_neg)
