"""The simulated world: PyBullet bodies stepped in lockstep with rotors, drag, wind, cables and the
autopilot bank. Simulated time advances only in `World.step()`.

Per physics step the work per body is exactly one getBasePositionAndOrientation, one
getBaseVelocity, one applyExternalForce and one applyExternalTorque (world frame); everything else
is batched numpy over all bodies (row i < N: robot i, row N: payload). See docs/PHYSICS.md.
"""
from __future__ import annotations

import warnings
from itertools import chain

import numpy as np
import pybullet as p

from mission.schema import Mission
from sim.aero import DragModel
from sim.airframe import load_airframe
from sim.bodies import (CollisionCounter, configure_client, create_ground, create_payload, create_platform,
                        load_quadrotor, payload_anchors_local_m, robot_start_positions)
from sim.cables import CableSet
from sim.rotors import RotorBank
from sim.state import WorldState

# Quaternion (x, y, z, w) -> rotation matrix as ONE product: R.flat = (q q^T).flat @ _QQ_TO_R.
_QQ_TO_R = np.zeros((16, 9))
for _ij, _terms in enumerate([
        [(0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, 1)], [(0, 1, 2), (2, 3, -2)], [(0, 2, 2), (1, 3, 2)],
        [(0, 1, 2), (2, 3, 2)], [(0, 0, -1), (1, 1, 1), (2, 2, -1), (3, 3, 1)], [(1, 2, 2), (0, 3, -2)],
        [(0, 2, 2), (1, 3, -2)], [(1, 2, 2), (0, 3, 2)], [(0, 0, -1), (1, 1, -1), (2, 2, 1), (3, 3, 1)]]):
    for _a, _b, _c in _terms:
        _QQ_TO_R[4 * _a + _b, _ij] = _c
_EPS = np.zeros((3, 3, 3))  # Levi-Civita: cross(a, b)_i = eps_ijk a_j b_k
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0
COLLISION_CHECK_HZ = 25.0
WIND_RATE_HZ = 50.0  # wind sample rate: low-altitude Dryden turbulence and 1-cos gusts are < 5 Hz


def quat_to_rot(q_xyzw: np.ndarray) -> np.ndarray:
    """(M, 4) unit quaternions (x, y, z, w) -> (M, 3, 3) rotation matrices (body -> world)."""
    qq = q_xyzw[:, :, None] * q_xyzw[:, None, :]
    return (qq.reshape(-1, 16) @ _QQ_TO_R).reshape(-1, 3, 3)


def _try_import(module: str):
    import importlib
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as err:
        if err.name != module:
            raise
        return None


class World:
    """Ground truth physics of one mission. `autopilot="auto"` builds the AutopilotBank if
    sim.autopilot.bank exists (None: motor commands come from `set_motor_commands`; or pass any
    object with `update(t_s, WorldState) -> (N, 4)`). `wind="auto"` builds sim.wind.WindField if
    it exists (None: still air; or pass any object with `sample(t_s, positions (M, 3))`)."""

    def __init__(self, mission: Mission, seed: int | None = None, gui: bool = False, *,
                 autopilot="auto", wind="auto"):
        self.mission = mission
        self.n = n = mission.robot_count
        robots = [mission.robot(k) for k in range(1, n + 1)]
        names = {r.airframe for r in robots}
        if len(names) != 1:
            raise ValueError(f"all robots must share one airframe, got {sorted(names)}")
        self.airframe = af = load_airframe(names.pop())
        self.dt_s = 1.0 / mission.physics_rate_hz
        self.t_s = 0.0
        self._k = 0
        self.seed = mission.seed if seed is None else int(seed)
        wind_ss, ap_ss = np.random.SeedSequence(self.seed).spawn(2)

        self.client = p.connect(p.GUI if gui else p.DIRECT)
        self.gui = gui
        try:
            self._build(mission, robots, autopilot, wind, wind_ss, ap_ss)
        except BaseException:
            p.disconnect(physicsClientId=self.client)
            self.client = None
            raise

    def _build(self, mission: Mission, robots, autopilot, wind, wind_ss, ap_ss) -> None:
        n, af = self.n, self.airframe
        configure_client(self.client, self.dt_s, mission.world.gravity_m_s2)
        self.ground_id = create_ground(self.client)
        self.platform_ids = [create_platform(self.client, pl) for pl in mission.world.platforms]
        self.payload_mass_kg = float(mission.payload.mass_kg)
        start = robot_start_positions(mission, af)
        self.robot_mass_kg = np.array([af.mass_kg + r.counterweight_kg for r in robots])
        self.robot_ids = [load_quadrotor(self.client, af, start[i], 0.0, robots[i].counterweight_kg)
                          for i in range(n)]
        self.payload_id = create_payload(self.client, mission.payload)
        self.body_ids = self.robot_ids + [self.payload_id]

        self.thrust_scale = np.array([r.thrust_scale for r in robots])
        self.rotors = RotorBank(af, n, self.dt_s, self.thrust_scale)
        self.drag = DragModel(af, n, mission.payload)
        self.cables = CableSet([r.cable_length_m for r in robots], self.robot_mass_kg, self.payload_mass_kg, self.dt_s,
                               [r.attached for r in robots])
        w_dt = self.cables.omega_max_rad_s(self.payload_mass_kg) * self.dt_s
        if w_dt > 1.0:
            warnings.warn(f"stiff cables: omega*dt = {w_dt:.2f} > 1 (raise physics_rate_hz)", stacklevel=2)
        self._hook_local_r = np.asarray(af.cable_attach_offset_m, dtype=float)
        self._anchor_local = payload_anchors_local_m(mission.payload, start[:, :2])   # (N, 3)
        self._g = mission.world.gravity_m_s2
        self._held = np.zeros(n, dtype=bool)
        self._held_pos = np.zeros((n, 3))
        self._held_vel = np.zeros((n, 3))
        self._held_quat = np.zeros((n, 4))
        self._wind = np.zeros((n + 1, 3))
        self._ft_slow = np.zeros((n + 1, 2, 3))
        ox, oy, oz = self._hook_local_r
        self._hook_skew_t = np.array([[0.0, -oz, oy], [oz, 0.0, -ox], [-oy, ox, 0.0]]).T  # f @ S^T = off x f
        self._any_held = False
        self._n13 = 13 * (n + 1)
        self._ft_b = np.zeros((n + 1, 2, 3))
        self._debug_lines: list[int] = []

        self.ap_every = max(1, int(round(mission.physics_rate_hz / mission.autopilot_rate_hz)))
        self.wind_every = self.ap_every * max(1, int(round(mission.autopilot_rate_hz / WIND_RATE_HZ)))
        self.wind = self._make_wind(wind, np.random.default_rng(wind_ss))
        self.autopilot = self._make_autopilot(autopilot, np.random.default_rng(ap_ss))
        self._read()
        self.cables.reset_rate(self._S[:n, 0:3] + np.einsum("nij,j->ni", self._R[:n], self._hook_local_r),
                               self._S[n, 0:3] + self._anchor_local @ self._R[n].T)
        self._update_drag()
        self._v_prev = self._S[:, 7:10].copy()
        self._coll_every = max(1, int(round(mission.physics_rate_hz / COLLISION_CHECK_HZ)))
        self._coll = CollisionCounter(self.robot_ids, self.ground_id, self.platform_ids, self.payload_id,
                                      af.collision_radius_m)
        self._coll.prime(self.client, self._S[:n, 0:3])
        over = (self.cables.stretch_m > 0.01 * self.cables.length_m) & self.cables.attached
        if over.any():
            warnings.warn(f"{int(over.sum())} cable(s) start stretched by up to "
                          f"{self.cables.stretch_m[over].max():.2f} m (robots farther from their payload anchor "
                          f"than the cable length): expect huge tensions", stacklevel=2)

    # ---------------------------------------------------------------- construction helpers
    def _make_wind(self, wind, rng):
        if wind != "auto":
            return wind
        mod = _try_import("sim.wind")
        if mod is None:
            return None
        return mod.WindField(self.mission.world.wind, rng, self.dt_s * self.wind_every)

    def _make_autopilot(self, autopilot, rng):
        if autopilot != "auto":
            return autopilot
        mod = _try_import("sim.autopilot.bank")
        if mod is None:
            return None
        return mod.AutopilotBank(self.n, self.airframe, self.dt_s * self.ap_every, rng, self.thrust_scale.copy(),
                                 self.robot_mass_kg.copy(), self.mission.sensors.gnss_noise_m, self.mission.home.alt_m)

    # ---------------------------------------------------------------- stepping
    def step(self, n_steps: int = 1) -> None:
        """Advance n_steps physics steps. The autopilot and the drag run at the autopilot rate,
        the wind is sampled at WIND_RATE_HZ, rotors and cables every physics step."""
        for _ in range(int(n_steps)):
            k = self._k
            if k % self.ap_every == 0:
                if self.wind is not None and k % self.wind_every == 0:
                    self._wind = np.asarray(self.wind.sample(self.t_s, self._S[:, 0:3]), dtype=float)
                if self.autopilot is not None:
                    self.rotors.set_commands(self.autopilot.update(self.t_s, self.state()))
                self._update_drag()
            self._apply_forces()
            p.stepSimulation(physicsClientId=self.client)
            self._k = k = k + 1
            self.t_s = k * self.dt_s
            self._v_prev = self._S[:, 7:10]
            self._read()
            if k % self._coll_every == 0:
                s = self._S
                self._coll.check(self.client, self.t_s, s[:self.n, 0:3], s[:self.n, 7:10], self._R[:self.n, 2, 2])
            if self.gui and k % 10 == 0:
                self._draw_cables()

    def _read(self) -> None:
        """One getBasePositionAndOrientation + getBaseVelocity per body -> self._S (N+1, 13)."""
        c = self.client
        gb, gv = p.getBasePositionAndOrientation, p.getBaseVelocity
        self._rows = rows = [gb(b, physicsClientId=c) + gv(b, physicsClientId=c) for b in self.body_ids]
        self._S = np.fromiter(chain.from_iterable(chain.from_iterable(rows)), float, self._n13).reshape(-1, 13)
        if self._any_held:
            self._reset_held()
        self._R = quat_to_rot(self._S[:, 3:7])
        self._Rt = self._R.transpose(0, 2, 1)

    def _reset_held(self) -> None:
        c = self.client
        for i in np.flatnonzero(self._held):
            if self._k > 0:
                self._held_pos[i] += self._held_vel[i] * self.dt_s
            pos, vel, q = self._held_pos[i].tolist(), self._held_vel[i].tolist(), self._held_quat[i].tolist()
            p.resetBasePositionAndOrientation(self.robot_ids[i], pos, q, physicsClientId=c)
            p.resetBaseVelocity(self.robot_ids[i], vel, [0, 0, 0], physicsClientId=c)
            self._S[i] = pos + q + vel + [0.0, 0.0, 0.0]
            self._rows[i] = (tuple(pos), tuple(q), tuple(vel), (0.0, 0.0, 0.0))

    def _update_drag(self) -> None:
        """Body-frame drag of all bodies against the local wind (held until the next tick)."""
        S, R = self._S, self._R
        v_air_b = ((S[:, 7:10] - self._wind)[:, None, :] @ R)[:, 0]      # R^T v per body
        self._ft_slow[:, 0] = self.drag.body_force(v_air_b, self.rotors.thrust_fraction_sum())

    def _apply_forces(self) -> None:
        """Sum rotor wrench, drag and cable forces into one world-frame force and torque per body."""
        n, S, R = self.n, self._S, self._R
        ft = self._ft_b                                  # (N+1, [force, torque], 3) body frame
        np.add(self._ft_slow[:n], self.rotors.step().reshape(n, 2, 3), out=ft[:n])
        ft[n] = self._ft_slow[n]
        ho = R[:n] @ self._hook_local_r                           # robot hook offsets, world
        ap = self._anchor_local @ R[n].T                          # payload anchor offsets, world
        f = self.cables.forces(S[:n, 0:3] + ho, S[n, 0:3] + ap)  # (N, 3) on robot hooks
        f_b = (f[:, None, :] @ R[:n])[:, 0]                      # R^T f per robot
        ft[:n, 0] += f_b
        ft[:n, 1] += f_b @ self._hook_skew_t                      # hook offset x force, body
        ftw = ft @ self._Rt                                       # rows: world force, world torque
        force, torque = ftw[:, 0], ftw[:, 1]
        force[n] -= np.add.reduce(f, 0)
        torque[n] -= np.einsum("ijk,nj,nk->i", _EPS, ap, f)      # sum of anchor x (-f)
        if self._any_held:
            force[:n][self._held] = 0.0
            force[:n, 2][self._held] = self.robot_mass_kg[self._held] * self._g
            torque[:n][self._held] = 0.0
        c, wf = self.client, p.WORLD_FRAME
        af, at = p.applyExternalForce, p.applyExternalTorque
        for b, fo, row, t in zip(self.body_ids, force.tolist(), self._rows, torque.tolist()):
            af(b, -1, fo, row[0], wf, physicsClientId=c)
            at(b, -1, t, wf, physicsClientId=c)

    # ---------------------------------------------------------------- readout
    def state(self) -> WorldState:
        """Ground-truth snapshot at t_s (arrays are copies)."""
        n, S, R = self.n, self._S, self._R
        hook = S[:n, 0:3] + np.einsum("nij,j->ni", R[:n], self._hook_local_r)
        return WorldState(
            t_s=self.t_s,
            robot_pos_m=S[:n, 0:3].copy(),
            robot_vel_m_s=S[:n, 7:10].copy(),
            robot_quat_xyzw=S[:n, 3:7].copy(),
            robot_omega_rad_s=np.einsum("nji,nj->ni", R[:n], S[:n, 10:13]),
            robot_accel_m_s2=(S[:n, 7:10] - self._v_prev[:n]) / self.dt_s,
            hook_pos_m=hook,
            payload_pos_m=S[n, 0:3].copy(),
            payload_vel_m_s=S[n, 7:10].copy(),
            payload_quat_xyzw=S[n, 3:7].copy(),
            tension_n=self.cables.tension_n.copy(),
            attached=self.cables.attached.copy(),
            wind_m_s=self._wind[:n].copy(),
            rotor_speed_rad_s=self.rotors.speed_rad_s.copy(),
        )

    @property
    def collisions(self) -> int:
        """Counted contact events (robot-robot, hard robot-ground/platform, robot-payload)."""
        return self._coll.count

    @property
    def collision_events(self):
        return list(self._coll.events)

    @property
    def payload_omega_rad_s(self) -> np.ndarray:
        """Payload angular velocity, payload body axes."""
        return self._R[self.n].T @ self._S[self.n, 10:13]

    # ---------------------------------------------------------------- events and inputs
    def set_motor_commands(self, cmd, settle: bool = False) -> None:
        """Normalised motor commands (N, 4) in [0, 1], held until replaced (the autopilot, if
        any, replaces them at its next tick). settle=True jumps rotor speeds to steady state."""
        self.rotors.set_commands(np.broadcast_to(np.asarray(cmd, dtype=float), (self.n, 4)))
        if settle:
            self.rotors.settle()

    def hover_command(self, extra_mass_kg=0.0) -> np.ndarray:
        """(N, 4) per-rotor command whose thrust equals each robot's weight (+ extra mass)."""
        w = (self.robot_mass_kg + extra_mass_kg) * self._g
        return np.repeat((w / (4.0 * self.rotors.max_rotor_thrust_n()))[:, None], 4, axis=1)

    def release_cable(self, i: int) -> None:
        """Robot i's gripper opens: its cable tension is zero from the next step on."""
        self.cables.release(i)

    def attach_cable(self, i: int) -> None:
        """Robot i hooks its cable to the payload hook."""
        self.cables.attach(i)

    def fail_motor(self, i: int, motor: int | None = None) -> None:
        """Motor failure on robot i: motor 1..4 (PX4 numbering) or None = all motors."""
        self.rotors.fail(i, motor)

    def hold_robots(self, indices, velocity_m_s=(0.0, 0.0, 0.0)) -> None:
        """Test/diagnostic: move robots kinematically (pinned at their current pose, or at a
        constant velocity); they feel no forces and do no work except through that motion."""
        for i in np.atleast_1d(indices):
            self._held[i] = True
            self._held_pos[i] = self._S[i, 0:3]
            self._held_quat[i] = self._S[i, 3:7]
            self._held_vel[i] = velocity_m_s
        self._any_held = bool(self._held.any())
        self._read()

    def free_robots(self, indices) -> None:
        self._held[np.atleast_1d(indices)] = False
        self._any_held = bool(self._held.any())

    def _draw_cables(self) -> None:
        s = self.state()
        for i in range(self.n):
            color = [0.1, 0.1, 0.1] if s.attached[i] else [0.8, 0.8, 0.8]
            end = s.payload_pos_m + self._R[self.n] @ self._anchor_local[i] if s.attached[i] else s.hook_pos_m[i] - [0, 0, 0.3]
            kw = {"replaceItemUniqueId": self._debug_lines[i]} if i < len(self._debug_lines) else {}
            uid = p.addUserDebugLine(s.hook_pos_m[i].tolist(), list(end), color, 1.5, physicsClientId=self.client, **kw)
            if i >= len(self._debug_lines):
                self._debug_lines.append(uid)

    def close(self) -> None:
        if self.client is not None:
            p.disconnect(physicsClientId=self.client)
            self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
