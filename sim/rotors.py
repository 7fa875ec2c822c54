"""Batched rotor model for N quadrotors (4 rotors each), all numpy, no per-robot Python.

- Command: normalised cmd in [0, 1] per rotor; thrust per rotor at steady state
  = cmd * max rotor thrust, so the rotor-speed command is w_cmd = w_max * sqrt(cmd).
- First-order motor lag on rotor speed, discretised exactly: w += (w_cmd - w) * (1 - exp(-dt/tau)).
- Thrust k_f w^2 along body +z, reaction yaw torque -dir * k_m w^2 about body z
  (dir = +1 for a CCW rotor seen from above, Airframe.rotor_spin_dirs), arm torques r x T.
- Saturation: cmd clipped to [0, 1] => w in [0, w_max].
- Heterogeneous capability: thrust_scale multiplies k_f and k_m (a bigger/smaller propulsion set).
- Motor failure: a failed rotor's command is forced to 0 (it spins down with the motor lag).

The body-frame wrench comes out of ONE matrix product: wrench = (w^2 @ W) * scale, where the
columns of W are [F_x, F_y, F_z, tau_x, tau_y, tau_z] (see `RotorBank.wrench_matrix`).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from sim.airframe import Airframe

# Columns of the wrench matrix (body FLU force, then torque).
FZ, TX, TY, TZ = 2, 3, 4, 5


@njit(cache=True)
def _speed_commands(cmd, failed, w_max, out):
    """out = w_max sqrt(clip(cmd, 0, 1)), NaN and failed rotors -> 0 (one compiled pass: this
    runs at the autopilot rate, where ~8 small numpy calls cost more than the work)."""
    for i in range(cmd.shape[0]):
        for j in range(4):
            c = cmd[i, j]
            if not (c > 0.0) or failed[i, j]:          # NaN, <= 0, failed
                c = 0.0
            elif c > 1.0:
                c = 1.0
            out[i, j] = w_max * np.sqrt(c)


class RotorBank:
    """Rotor speeds and body-frame wrench of N quadrotors."""

    def __init__(self, airframe: Airframe, n: int, dt_s: float, thrust_scale: np.ndarray | None = None):
        self.airframe = airframe
        self.n = n
        self.dt_s = dt_s
        self.w_max = float(airframe.max_rotor_speed_rad_s)
        self.alpha = 1.0 - np.exp(-dt_s / airframe.motor_time_constant_s)
        self.scale = np.ones(n) if thrust_scale is None else np.asarray(thrust_scale, dtype=float).reshape(n)
        self._w = np.zeros((2, n, 4))        # speeds, commanded speeds: views, updated in place
        self.speed_rad_s, self.cmd_speed_rad_s = self._w
        self.failed = np.zeros((n, 4), dtype=bool)
        self.W = self.wrench_matrix(airframe)
        self._scale_col = self.scale[:, None]

    @staticmethod
    def wrench_matrix(af: Airframe) -> np.ndarray:
        """(4, 6): w^2 (per rotor) -> [F_x, F_y, F_z, tau_x, tau_y, tau_z] (FLU body).

        tau = r x (0, 0, k_f w^2) = (y k_f w^2, -x k_f w^2, 0); yaw = -dir k_m w^2."""
        r = af.rotor_positions_m()
        W = np.zeros((4, 6))
        W[:, FZ] = af.k_f
        W[:, TX] = af.k_f * r[:, 1]
        W[:, TY] = -af.k_f * r[:, 0]
        W[:, TZ] = -af.rotor_spin_dirs() * af.k_m
        return W

    def max_rotor_thrust_n(self) -> np.ndarray:
        """(N,) full-throttle thrust of one rotor of each robot."""
        return self.scale * self.airframe.k_f * self.w_max ** 2

    def set_commands(self, cmd: np.ndarray) -> None:
        """cmd (N, 4) normalised in [0, 1] (clipped; NaN -> 0)."""
        c = np.ascontiguousarray(cmd, dtype=np.float64).reshape(self.n, 4)
        _speed_commands(c, self.failed, self.w_max, self.cmd_speed_rad_s)

    def settle(self) -> None:
        """Jump rotor speeds to their commanded steady state (tests, initial hover)."""
        self.speed_rad_s[:] = self.cmd_speed_rad_s

    def fail(self, i: int, motor: int | None) -> None:
        """Motor failure of robot i: motor 1..4 (PX4 numbering) or None = all four."""
        if motor is None:
            self.failed[i, :] = True
        else:
            if not 1 <= int(motor) <= 4:
                raise ValueError(f"motor must be 1..4 or None, got {motor}")
            self.failed[i, int(motor) - 1] = True
        self.cmd_speed_rad_s[self.failed] = 0.0

    def restore(self, i: int, motor: int | None) -> None:
        """Robot i's motor 1..4 (None: all) works again (failure injection OK)."""
        if motor is None:
            self.failed[i, :] = False
        else:
            if not 1 <= int(motor) <= 4:
                raise ValueError(f"motor must be 1..4 or None, got {motor}")
            self.failed[i, int(motor) - 1] = False

    def thrust_fraction_sum(self) -> np.ndarray:
        """(N,) sum over rotors of thrust / nominal max rotor thrust (the rotor-drag factor)."""
        w = self.speed_rad_s
        return np.einsum("ij,ij->i", w, w) * (self.scale / self.w_max ** 2)

    def step(self) -> np.ndarray:
        """Advance the motor lag one physics step; return the body wrench (N, 6) (see module doc)."""
        w = self.speed_rad_s
        w += (self.cmd_speed_rad_s - w) * self.alpha
        return ((w * w) @ self.W) * self._scale_col
