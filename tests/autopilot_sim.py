"""A small vectorised 6-DOF test integrator for the autopilot (motor lag, thrust k_f w^2, yaw
torque k_m w^2, rigid body, flat ground), independent of sim/world.py, flight helpers, and the
numpy quaternion helpers (`quat`) the tests assert with."""
from __future__ import annotations

import math

import numpy as np

from sim.airframe import load_airframe
from sim.autopilot.api import CommandResult
from sim.autopilot.bank import AutopilotBank
from sim.state import WorldState

AF = load_airframe("quadrotor")


class quat:
    """Row-wise numpy quaternion helpers, (w, x, y, z), arrays (N, 4) and vectors (N, 3);
    rotations map body (FLU) vectors to the world (ENU)."""

    @staticmethod
    def rownorm(x, keepdims=False):
        return np.sqrt(np.add.reduce(x * x, axis=-1, keepdims=keepdims))

    @staticmethod
    def mul(a, b):
        """Hamilton product a * b."""
        aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
        bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
        out = np.empty(np.broadcast_shapes(a.shape, b.shape))
        out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
        out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
        out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
        out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
        return out

    @staticmethod
    def normalize(q):
        n = quat.rownorm(q, keepdims=True)
        return q / np.where(n > 0, n, 1.0)

    @staticmethod
    def canonical(q):
        """Same rotation with w >= 0."""
        return np.where(q[..., :1] < 0, -q, q)

    @staticmethod
    def cross(a, b):
        ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
        bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
        out = np.empty(np.broadcast_shapes(a.shape, b.shape))
        out[..., 0] = ay * bz - az * by
        out[..., 1] = az * bx - ax * bz
        out[..., 2] = ax * by - ay * bx
        return out

    @staticmethod
    def rotate(q, v):
        """Rotate body vectors v (N, 3) into the world by q (N, 4)."""
        w, u = q[..., :1], q[..., 1:]
        t = 2.0 * quat.cross(u, v)
        return v + w * t + quat.cross(u, t)

    @staticmethod
    def body_z(q):
        """The body z axis (thrust axis) in the world."""
        w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)

    @staticmethod
    def yaw(q):
        """ENU yaw (heading of body x from east, counter-clockwise), rad."""
        w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    @staticmethod
    def small_rotation(delta_rad):
        """Rotation vectors (N, 3) (small) -> quaternions."""
        ang = quat.rownorm(delta_rad, keepdims=True)
        half = 0.5 * ang
        s = np.where(ang > 1e-12, np.sin(half) / np.where(ang > 1e-12, ang, 1.0), 0.5)
        return np.concatenate([np.cos(half), s * delta_rad], axis=-1)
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
