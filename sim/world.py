"""The simulated world: PyBullet bodies stepped in lockstep with rotors, drag, wind, cables and the
autopilot bank. Simulated time advances only in `World.step()`.

Per physics step the work per body is exactly one state read (position, orientation, velocity)
and one world-frame force and torque; everything else is batched numpy over all bodies (row i < N:
robot i, row N: payload). See docs/PHYSICS.md. The reads and forces go through sim/bullet_direct.py
when it attaches (one state request per body, the forces in a few multi-entry commands, from
compiled loops), else through pybullet's Python calls (getBasePositionAndOrientation +
getBaseVelocity, applyExternalForce + applyExternalTorque per body); both give the same flight.
"""
from __future__ import annotations

import warnings
from itertools import chain

import numpy as np
import pybullet as p

from mission.schema import Mission
from sim.aero import DragModel
from sim import bullet_direct
from sim.bullet_direct import run_kernel
from sim.airframe import load_airframe
from sim.bodies import (CollisionCounter, configure_client, create_ground, create_payload, create_platform,
                        load_quadrotor, payload_anchors_local_m, robot_start_positions)
from sim.cables import CableSet
from sim.rotors import RotorBank
from sim.state import WorldState
from sim.world_kernels import drag_kernel, forces_kernel, rotations_kernel, state_kernel, tick_kernel  # noqa: F401

COLLISION_CHECK_HZ = 25.0
WIND_RATE_HZ = 50.0  # wind sample rate: low-altitude Dryden turbulence and 1-cos gusts are < 5 Hz


def quat_to_rot(q_xyzw: np.ndarray) -> np.ndarray:
    """(M, 4) unit quaternions (x, y, z, w) -> (M, 3, 3) rotation matrices (body -> world)."""
    S = np.zeros((len(q_xyzw), 13))
    S[:, 3:7] = q_xyzw
    R = np.empty((len(q_xyzw), 3, 3))
    rotations_kernel(S, R)
    return R


# fused per-step kernels: sim/world_kernels.py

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
    object with `update(t_s, WorldState) -> (N, 4)`; the WorldState it gets is the world's own
    tick buffer, overwritten at the next tick, and its tension_n / attached are the cable model's
    live arrays, updated every physics step: copy what you keep). `wind="auto"` builds sim.wind.WindField if
    it exists (None: still air; or pass any object with `sample(t_s, positions (M, 3))`)."""

    def __init__(self, mission: Mission, seed: int | None = None, gui: bool = False, *,
                 autopilot="auto", wind="auto"):
        self.mission = mission = mission.world_truth()     # the world is built from the truth
        self.n = n = mission.robot_count
        robots = [mission.robot(k) for k in range(1, n + 1)]
        names = {r.airframe for r in robots}
        if len(names) != 1:
            raise ValueError(f"all robots must share one airframe, got {sorted(names)}")
        self.airframe = af = load_airframe(names.pop())
        self.dt_s = 1.0 / mission.physics_rate_hz
        self.t_s = 0.0
        self._k = 0
        self.version = 0        # +1 on every call that may change the state: two state()s at one version are equal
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
        self._direct = None if self.gui else bullet_direct.attach(self.client, self.body_ids, self.ground_id)
        self._run_head = None if self._direct is None else self._direct.run_args()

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
        self._drag_b = np.zeros((n + 1, 3))          # body-frame drag, held between autopilot ticks
        self._any_held = False
        self._n13 = 13 * (n + 1)
        self._R = np.empty((n + 1, 3, 3))
        self._R_ok = False                           # self._R matches self._S (see _rot)
        self._ft = np.zeros((n + 1, 2, 3))           # world-frame force, torque per body
        self._force, self._torque = self._ft[:, 0], self._ft[:, 1]
        self._external_n = np.zeros((n + 1, 3))      # scripted world-frame force per body (set_external_force)
        self._any_external = False
        self._rp = np.zeros((3, n))                 # kernel's per-robot params: scale, held weight, held
        self._rp[0] = self.rotors.scale
        self._rp[1] = self.robot_mass_kg * self._g
        self._snap = np.zeros(n, dtype=np.bool_)
        self._scale_over_wmax2 = self.thrust_scale / self.rotors.w_max ** 2
        self._debug_lines: list[int] = []
        self._tick_v3, self._tick_v4, self._tick_pl = np.empty((6, n, 3)), np.empty((2, n, 4)), np.empty(10)
        self._tick_state = self._state_from(self._tick_v3, self._tick_v4, self._tick_pl,
                                            self.cables.tension_n, self.cables.attached)

        self.ap_every = max(1, int(round(mission.physics_rate_hz / mission.autopilot_rate_hz)))
        self.wind_every = self.ap_every * max(1, int(round(mission.autopilot_rate_hz / WIND_RATE_HZ)))
        self.wind = self._make_wind(wind, np.random.default_rng(wind_ss))
        self.autopilot = self._make_autopilot(autopilot, np.random.default_rng(ap_ss))
        self._read()
        R = self._rot()
        self.cables.reset_rate(self._S[:n, 0:3] + np.einsum("nij,j->ni", R[:n], self._hook_local_r),
                               self._S[n, 0:3] + self._anchor_local @ R[n].T)
        self._update_drag()
        self._S_prev = self._S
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
        the wind is sampled at WIND_RATE_HZ, rotors and cables every physics step. The steps
        between two autopilot ticks or contact checks run in one compiled call when the direct
        path is attached (`_run`: the same operations in the same order), else one by one."""
        self.version += 1
        ap_every, wind_every, coll_every = self.ap_every, self.wind_every, self._coll_every
        wind, autopilot, gui, direct = self.wind, self.autopilot, self.gui, self._direct
        k = self._k
        end = k + int(n_steps)
        while k < end:
            if k % ap_every == 0:
                if wind is not None and k % wind_every == 0:
                    self._wind = np.ascontiguousarray(wind.sample(self.t_s, self._S[:, 0:3]), dtype=float)
                if autopilot is not None:               # drag is computed from the same state, first
                    self.rotors.set_commands(autopilot.update(self.t_s, self._tick_snapshot()))
                else:
                    self._update_drag()
            if direct is not None and not (self._any_held or self._any_external):
                self._run(min(end, (k // ap_every + 1) * ap_every, (k // coll_every + 1) * coll_every) - k)
            else:
                self._step_one()
            k = self._k
            if k % coll_every == 0:
                s, n = self._S, self.n
                self._coll.check(self.client, self.t_s, s[:n, 0:3], s[:n, 7:10], self._rot()[:n, 2, 2])
            if gui and k % 10 == 0:
                self._draw_cables()

    def _step_one(self) -> None:
        """One physics step from Python: forces, one stepSimulation, every body's read."""
        self._apply_forces()
        p.stepSimulation(self.client)
        self._k += 1
        self.t_s = self._k * self.dt_s
        self._S_prev = self._S
        self._read()

    def _run(self, m: int) -> None:
        """m physics steps (no autopilot tick, wind sample or contact check between them) in one
        compiled call (bullet_direct.run_kernel): each step's states land in a fresh buffer, so
        `_S` / `_S_prev` are fresh as after `_read`. A cable that snaps stops the call before that
        step's forces go out: the step is completed here as `_apply_forces` does it."""
        rt, cb = self.rotors, self.cables
        while m > 0:
            out = np.empty((m, self.n + 1, 13))
            code = run_kernel(*self._run_head, self._S, out, self._R, rt._w, rt.alpha, rt.W, self._rp,
                              self._drag_b, self._hook_local_r, self._anchor_local, cb._buf, cb.breaking_n, self._snap,
                              self._ft)
            if code < 0:
                raise RuntimeError(f"pybullet: the state request of body {int(self._direct.ids[-1 - code])} failed")
            done = code >> 1
            if done:
                self._S_prev = out[done - 2] if done >= 2 else self._S
                self._S = out[done - 1]
                self._k += done
                self.t_s = self._k * self.dt_s
            m -= done
            self._R_ok = bool(code & 1)                # forces computed on the current state: R matches it
            if code & 1:
                cb.snap(self._snap)
                self._direct.apply(self._ft, self._S)
                p.stepSimulation(self.client)
                self._k += 1
                self.t_s = self._k * self.dt_s
                self._S_prev = self._S
                self._read()
                m -= 1

    def _read(self) -> None:
        """Every body's state -> self._S (N+1, 13), a fresh array (self._S_prev keeps the last)."""
        if self._direct is not None:
            S = np.empty((self.n + 1, 13))
            self._direct.read(S)
            self._S = S
        else:
            c = self.client
            gb, gv = p.getBasePositionAndOrientation, p.getBaseVelocity
            self._rows = rows = [gb(b, c) + gv(b, c) for b in self.body_ids]   # positional: kwargs cost 0.3 us/call
            self._S = np.fromiter(chain.from_iterable(chain.from_iterable(rows)), float, self._n13).reshape(-1, 13)
        self._R_ok = False
        if self._any_held:
            self._reset_held()

    def _rot(self) -> np.ndarray:
        """(N+1, 3, 3) body -> world rotations of the current state (computed when first needed:
        the force kernel recomputes them every step anyway)."""
        if not self._R_ok:
            rotations_kernel(self._S, self._R)
            self._R_ok = True
        return self._R

    def _reset_held(self) -> None:
        c = self.client
        for i in np.flatnonzero(self._held):
            if self._k > 0:
                self._held_pos[i] += self._held_vel[i] * self.dt_s
            pos, vel, q = self._held_pos[i].tolist(), self._held_vel[i].tolist(), self._held_quat[i].tolist()
            p.resetBasePositionAndOrientation(self.robot_ids[i], pos, q, physicsClientId=c)
            p.resetBaseVelocity(self.robot_ids[i], vel, [0, 0, 0], physicsClientId=c)
            self._S[i] = pos + q + vel + [0.0, 0.0, 0.0]
            if self._direct is None:
                self._rows[i] = (tuple(pos), tuple(q), tuple(vel), (0.0, 0.0, 0.0))

    def _update_drag(self) -> None:
        """Body-frame drag of all bodies against the local wind (held until the next tick)."""
        drag_kernel(self._S, self._rot(), self._wind, self.rotors.speed_rad_s, self._scale_over_wmax2,
                    self.drag.half_rho_cda, self.drag.rotor_drag_coefficient, self._drag_b)

    def _apply_forces(self) -> None:
        """Rotor lag, cables and the sum of rotor wrench, drag and cable forces (forces_kernel),
        then per body one world-frame force at its base position and one torque."""
        rt, cb = self.rotors, self.cables
        nsnap = forces_kernel(self._S, self._R, rt._w, rt.alpha, rt.W, self._rp, self._drag_b, self._hook_local_r,
                              self._anchor_local, cb._buf, cb.breaking_n, self._snap, self._ft)
        self._R_ok = True
        if nsnap:
            cb.snap(self._snap)
        if self._any_external:
            self._force += self._external_n
        if self._direct is not None:
            self._direct.apply(self._ft, self._S)
            return
        c, wf = self.client, p.WORLD_FRAME
        af, at = p.applyExternalForce, p.applyExternalTorque
        for b, (fo, t), row in zip(self.body_ids, self._ft.tolist(), self._rows):
            af(b, -1, fo, row[0], wf, c)
            at(b, -1, t, wf, c)

    # ---------------------------------------------------------------- readout
    def state(self) -> WorldState:
        """Ground-truth snapshot at t_s (arrays are fresh: views into new buffers, never into the
        world's own)."""
        return self._snapshot()

    def _tick_snapshot(self) -> WorldState:
        """The autopilot's input at a tick: the body drag is updated and the state written into the
        world's persistent tick buffers in one kernel call (no allocation: the autopilot ticks at
        250 Hz and a fresh WorldState cost ~3 us, a sixth of a 1-robot step)."""
        v3, v4, pl = self._tick_v3, self._tick_v4, self._tick_pl
        tick_kernel(self._S, self._R, self._S_prev, self._hook_local_r, 1.0 / self.dt_s, self._wind,
                    self.rotors.speed_rad_s, self._scale_over_wmax2, self.drag.half_rho_cda,
                    self.drag.rotor_drag_coefficient, self._drag_b, v3, v4, pl)
        self._R_ok = True
        self._tick_state.t_s = self.t_s
        return self._tick_state

    def _snapshot(self) -> WorldState:
        """state() in fresh buffers."""
        n = self.n
        v3, v4, pl = np.empty((6, n, 3)), np.empty((2, n, 4)), np.empty(10)
        state_kernel(self._S, self._rot(), self._S_prev, self._hook_local_r, 1.0 / self.dt_s, self._wind,
                     self.rotors.speed_rad_s, v3, v4, pl)
        st = self._state_from(v3, v4, pl, self.cables.tension_n.copy(), self.cables.attached.copy())
        st.thrust_saturated = (self.rotors.cmd_speed_rad_s >= self.rotors.w_max).any(axis=1)
        return st

    def _state_from(self, v3, v4, pl, tension_n, attached) -> WorldState:
        return WorldState(t_s=self.t_s, robot_pos_m=v3[0], robot_vel_m_s=v3[1], robot_quat_xyzw=v4[0],
                          robot_omega_rad_s=v3[2], robot_accel_m_s2=v3[3], hook_pos_m=v3[4],
                          payload_pos_m=pl[0:3], payload_vel_m_s=pl[7:10], payload_quat_xyzw=pl[3:7],
                          tension_n=tension_n, attached=attached, wind_m_s=v3[5], rotor_speed_rad_s=v4[1])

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
        return self._rot()[self.n].T @ self._S[self.n, 10:13]

    # ---------------------------------------------------------------- events and inputs
    def set_motor_commands(self, cmd, settle: bool = False) -> None:
        """Normalised motor commands (N, 4) in [0, 1], held until replaced (the autopilot, if
        any, replaces them at its next tick). settle=True jumps rotor speeds to steady state."""
        self.version += 1
        self.rotors.set_commands(np.broadcast_to(np.asarray(cmd, dtype=float), (self.n, 4)))
        if settle:
            self.rotors.settle()

    def hover_command(self, extra_mass_kg=0.0) -> np.ndarray:
        """(N, 4) per-rotor command whose thrust equals each robot's weight (+ extra mass)."""
        w = (self.robot_mass_kg + extra_mass_kg) * self._g
        return np.repeat((w / (4.0 * self.rotors.max_rotor_thrust_n()))[:, None], 4, axis=1)

    def release_cable(self, i: int) -> None:
        """Robot i's gripper opens: its cable tension is zero from the next step on."""
        self.version += 1
        self.cables.release(i)

    def cable_span_m(self, i: int) -> float:
        """Current distance from robot i's cable hook to its anchor on the payload."""
        st = self.state()
        anchor = st.payload_pos_m + self._rot()[self.n] @ self._anchor_local[i]
        return float(np.linalg.norm(anchor - st.hook_pos_m[i]))

    def attach_cable(self, i: int, reach_tolerance: float = 0.01) -> bool:
        """Robot i hooks its cable to the payload - only if the cable reaches: a hook further
        than the cable length (+ reach_tolerance of it) from its anchor cannot be hooked (hooking
        it anyway would start the cord stretched: kilonewtons, a snapped cable). True if hooked."""
        self.version += 1
        if self.cable_span_m(i) > self.cables.length_m[i] * (1.0 + reach_tolerance):
            return False
        self.cables.attach(i)
        return True

    def set_external_force(self, i: int, force_n) -> None:
        """A scripted world-frame force (N, ENU) on robot i's centre of mass, held every physics
        step until replaced (zero removes it): a disturbance no flight stack or autopilot is told
        about (tools/model_vs_px4.py's load step)."""
        self.version += 1
        self._external_n[i] = np.asarray(force_n, dtype=float).reshape(3)
        self._any_external = bool(np.any(self._external_n != 0.0))

    def fail_motor(self, i: int, motor: int | None = None) -> None:
        """Motor failure on robot i: motor 1..4 (PX4 numbering) or None = all motors."""
        self.version += 1
        self.rotors.fail(i, motor)

    def restore_motor(self, i: int, motor: int | None = None) -> None:
        """Undo `fail_motor` (MAV_CMD_INJECT_FAILURE motor OK): motor 1..4 or None = all."""
        self.version += 1
        self.rotors.restore(i, motor)

    def hold_robots(self, indices, velocity_m_s=(0.0, 0.0, 0.0)) -> None:
        """Test/diagnostic: move robots kinematically (pinned at their current pose, or at a
        constant velocity); they feel no forces and do no work except through that motion."""
        self.version += 1
        for i in np.atleast_1d(indices):
            self._held[i] = True
            self._rp[2, i] = 1.0
            self._held_pos[i] = self._S[i, 0:3]
            self._held_quat[i] = self._S[i, 3:7]
            self._held_vel[i] = velocity_m_s
        self._any_held = bool(self._held.any())
        self._read()

    def free_robots(self, indices) -> None:
        self.version += 1
        self._held[np.atleast_1d(indices)] = False
        self._rp[2] = self._held
        self._any_held = bool(self._held.any())

    def _draw_cables(self) -> None:
        s = self.state()
        for i in range(self.n):
            color = [0.1, 0.1, 0.1] if s.attached[i] else [0.8, 0.8, 0.8]
            end = s.payload_pos_m + self._rot()[self.n] @ self._anchor_local[i] if s.attached[i] else s.hook_pos_m[i] - [0, 0, 0.3]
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
