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
from numba import njit

from mission.schema import Mission
from sim.aero import DragModel
from sim.airframe import load_airframe
from sim.bodies import (CollisionCounter, configure_client, create_ground, create_payload, create_platform,
                        load_quadrotor, payload_anchors_local_m, robot_start_positions)
from sim.cables import CableSet
from sim.rotors import RotorBank
from sim.state import WorldState

COLLISION_CHECK_HZ = 25.0
WIND_RATE_HZ = 50.0  # wind sample rate: low-altitude Dryden turbulence and 1-cos gusts are < 5 Hz


def quat_to_rot(q_xyzw: np.ndarray) -> np.ndarray:
    """(M, 4) unit quaternions (x, y, z, w) -> (M, 3, 3) rotation matrices (body -> world)."""
    S = np.zeros((len(q_xyzw), 13))
    S[:, 3:7] = q_xyzw
    R = np.empty((len(q_xyzw), 3, 3))
    rotations_kernel(S, R)
    return R


# ---------------------------------------------------------------- fused per-step kernels (numba)
# One compiled call replaces ~40 small numpy calls per physics step (their ~1 us dispatch each
# dominated the world's cost at 1-10 robots). Plain loops, no fastmath: IEEE results, same on
# every run. tests/test_world.py checks them against the straightforward numpy formulation.

@njit(cache=True)
def rotations_kernel(S, R):
    """Rotation matrices R (M, 3, 3) from the quaternions (x, y, z, w) in state rows S[:, 3:7]."""
    for b in range(S.shape[0]):
        x, y, z, w = S[b, 3], S[b, 4], S[b, 5], S[b, 6]
        R[b, 0, 0] = x * x - y * y - z * z + w * w
        R[b, 0, 1] = 2.0 * (x * y - z * w)
        R[b, 0, 2] = 2.0 * (x * z + y * w)
        R[b, 1, 0] = 2.0 * (x * y + z * w)
        R[b, 1, 1] = -x * x + y * y - z * z + w * w
        R[b, 1, 2] = 2.0 * (y * z - x * w)
        R[b, 2, 0] = 2.0 * (x * z - y * w)
        R[b, 2, 1] = 2.0 * (y * z + x * w)
        R[b, 2, 2] = -x * x - y * y + z * z + w * w


@njit(cache=True)
def drag_kernel(S, R, wind, w, scale_over_wmax2, half_rho_cda, rotor_drag, out_body):
    """Body-frame drag (M, 3) of all bodies (row M-1: payload) against the local wind: quadratic
    body drag plus linear rotor drag (robots, scaled by the sum of rotor thrust fractions)."""
    n = S.shape[0] - 1
    for b in range(n + 1):
        ax, ay, az = S[b, 7] - wind[b, 0], S[b, 8] - wind[b, 1], S[b, 9] - wind[b, 2]
        vx = R[b, 0, 0] * ax + R[b, 1, 0] * ay + R[b, 2, 0] * az        # R^T v_air
        vy = R[b, 0, 1] * ax + R[b, 1, 1] * ay + R[b, 2, 1] * az
        vz = R[b, 0, 2] * ax + R[b, 1, 2] * ay + R[b, 2, 2] * az
        speed = np.sqrt(vx * vx + vy * vy + vz * vz)
        lin = 0.0
        if b < n:
            s = 0.0
            for j in range(4):
                s += w[b, j] * w[b, j]
            lin = rotor_drag * s * scale_over_wmax2[b]
        out_body[b, 0] = -vx * (half_rho_cda[b, 0] * speed + lin)
        out_body[b, 1] = -vy * (half_rho_cda[b, 1] * speed + lin)
        out_body[b, 2] = -vz * (half_rho_cda[b, 2] * speed)


@njit(cache=True)
def forces_kernel(S, R, wv, alpha, W, rp, drag_b, hook_r, anchor_local, cab, breaking_n, snap, ft):
    """One physics step of everything explicit: rotation matrices, motor lag, rotor wrench,
    tension-only cables, and the world-frame force ft[:, 0] and torque ft[:, 1] per body: rotor +
    drag (body frame, rotated) + cable at the hook; the payload (last row) gets drag minus every
    cable force and anchor x (-f). Packed arguments (few arguments: dispatch costs ~0.1 us each):
    wv (2, N, 4) = rotor speeds (updated) and commanded speeds; rp (3, N) = thrust scale, weight
    of a held robot, held flag; cab (6, N) = CableSet._buf (k, c/dt, length, previous distance,
    tension, stretch; last three updated). Returns the number of cables that just snapped
    (tension > breaking_n; their tension is 0, `snap` marks them)."""
    w, w_cmd = wv[0], wv[1]
    scale, held_fz, held = rp[0], rp[1], rp[2]
    k_att, c_att_dt, length, dist_prev, tension, stretch = cab[0], cab[1], cab[2], cab[3], cab[4], cab[5]
    force, torque = ft[:, 0], ft[:, 1]
    n = S.shape[0] - 1
    rotations_kernel(S, R)
    fpx = fpy = fpz = tpx = tpy = tpz = 0.0
    nsnap = 0
    px, py, pz = S[n, 0], S[n, 1], S[n, 2]
    for i in range(n):
        bx = by = bz = tx = ty = tz = 0.0
        for j in range(4):                             # motor lag, then (w^2 @ W) * scale
            wj = w[i, j] + (w_cmd[i, j] - w[i, j]) * alpha
            w[i, j] = wj
            w2 = wj * wj
            bx += w2 * W[j, 0]
            by += w2 * W[j, 1]
            bz += w2 * W[j, 2]
            tx += w2 * W[j, 3]
            ty += w2 * W[j, 4]
            tz += w2 * W[j, 5]
        sc = scale[i]
        bx, by, bz = bx * sc + drag_b[i, 0], by * sc + drag_b[i, 1], bz * sc + drag_b[i, 2]
        tx, ty, tz = tx * sc, ty * sc, tz * sc
        r = R[i]
        hx = r[0, 0] * hook_r[0] + r[0, 1] * hook_r[1] + r[0, 2] * hook_r[2]   # hook offset, world
        hy = r[1, 0] * hook_r[0] + r[1, 1] * hook_r[1] + r[1, 2] * hook_r[2]
        hz = r[2, 0] * hook_r[0] + r[2, 1] * hook_r[1] + r[2, 2] * hook_r[2]
        al = anchor_local[i]
        ax = R[n, 0, 0] * al[0] + R[n, 0, 1] * al[1] + R[n, 0, 2] * al[2]      # anchor offset, world
        ay = R[n, 1, 0] * al[0] + R[n, 1, 1] * al[1] + R[n, 1, 2] * al[2]
        az = R[n, 2, 0] * al[0] + R[n, 2, 1] * al[1] + R[n, 2, 2] * al[2]
        dx, dy, dz = px + ax - (S[i, 0] + hx), py + ay - (S[i, 1] + hy), pz + az - (S[i, 2] + hz)
        dist = np.sqrt(dx * dx + dy * dy + dz * dz)
        e = dist - length[i]
        t = k_att[i] * e + c_att_dt[i] * (dist - dist_prev[i])
        if not (e > 0.0) or not (t > 0.0):             # slack, or the damper would push: no force
            t = 0.0
        snap[i] = t > breaking_n
        if snap[i]:
            t = 0.0
            nsnap += 1
        dist_prev[i] = dist
        stretch[i] = e
        tension[i] = t
        s = t / max(dist, 1e-9)
        fx, fy, fz = s * dx, s * dy, s * dz
        fpx -= fx
        fpy -= fy
        fpz -= fz
        tpx -= ay * fz - az * fy
        tpy -= az * fx - ax * fz
        tpz -= ax * fy - ay * fx
        if held[i] != 0.0:                             # kinematic robot: only its weight is cancelled
            force[i, 0] = force[i, 1] = 0.0
            force[i, 2] = held_fz[i]
            torque[i, 0] = torque[i, 1] = torque[i, 2] = 0.0
            continue
        force[i, 0] = r[0, 0] * bx + r[0, 1] * by + r[0, 2] * bz + fx
        force[i, 1] = r[1, 0] * bx + r[1, 1] * by + r[1, 2] * bz + fy
        force[i, 2] = r[2, 0] * bx + r[2, 1] * by + r[2, 2] * bz + fz
        torque[i, 0] = r[0, 0] * tx + r[0, 1] * ty + r[0, 2] * tz + hy * fz - hz * fy
        torque[i, 1] = r[1, 0] * tx + r[1, 1] * ty + r[1, 2] * tz + hz * fx - hx * fz
        torque[i, 2] = r[2, 0] * tx + r[2, 1] * ty + r[2, 2] * tz + hx * fy - hy * fx
    r = R[n]
    bx, by, bz = drag_b[n, 0], drag_b[n, 1], drag_b[n, 2]
    force[n, 0] = r[0, 0] * bx + r[0, 1] * by + r[0, 2] * bz + fpx
    force[n, 1] = r[1, 0] * bx + r[1, 1] * by + r[1, 2] * bz + fpy
    force[n, 2] = r[2, 0] * bx + r[2, 1] * by + r[2, 2] * bz + fpz
    torque[n, 0], torque[n, 1], torque[n, 2] = tpx, tpy, tpz
    return nsnap


@njit(cache=True)
def state_kernel(S, R, S_prev, hook_r, inv_dt, wind, w, v3, v4, pl):
    """Snapshot fields for WorldState: v3 (6, N, 3) = pos, vel, body rates (R^T omega),
    acceleration (velocity difference / dt), hook position, wind; v4 (2, N, 4) = quaternion,
    rotor speeds; pl (10,) = payload pos, vel, quaternion. R must match S."""
    n = S.shape[0] - 1
    for i in range(n):
        r = R[i]
        for c in range(3):
            v3[0, i, c] = S[i, c]
            v3[1, i, c] = S[i, 7 + c]
            v3[2, i, c] = r[0, c] * S[i, 10] + r[1, c] * S[i, 11] + r[2, c] * S[i, 12]
            v3[3, i, c] = (S[i, 7 + c] - S_prev[i, 7 + c]) * inv_dt
            v3[4, i, c] = S[i, c] + r[c, 0] * hook_r[0] + r[c, 1] * hook_r[1] + r[c, 2] * hook_r[2]
            v3[5, i, c] = wind[i, c]
        for c in range(4):
            v4[0, i, c] = S[i, 3 + c]
            v4[1, i, c] = w[i, c]
    for c in range(10):
        pl[c] = S[n, c]


@njit(cache=True)
def tick_kernel(S, R, S_prev, hook_r, inv_dt, wind, w, scale_over_wmax2, half_rho_cda, rotor_drag, drag_b,
                v3, v4, pl):
    """Autopilot tick in one call: rotations, drag (drag_kernel) and the snapshot (state_kernel)."""
    rotations_kernel(S, R)
    drag_kernel(S, R, wind, w, scale_over_wmax2, half_rho_cda, rotor_drag, drag_b)
    state_kernel(S, R, S_prev, hook_r, inv_dt, wind, w, v3, v4, pl)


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
        self._drag_b = np.zeros((n + 1, 3))          # body-frame drag, held between autopilot ticks
        self._any_held = False
        self._n13 = 13 * (n + 1)
        self._R = np.empty((n + 1, 3, 3))
        self._R_ok = False                           # self._R matches self._S (see _rot)
        self._ft = np.zeros((n + 1, 2, 3))           # world-frame force, torque per body
        self._force, self._torque = self._ft[:, 0], self._ft[:, 1]
        self._rp = np.zeros((3, n))                 # kernel's per-robot params: scale, held weight, held
        self._rp[0] = self.rotors.scale
        self._rp[1] = self.robot_mass_kg * self._g
        self._snap = np.zeros(n, dtype=np.bool_)
        self._scale_over_wmax2 = self.thrust_scale / self.rotors.w_max ** 2
        self._debug_lines: list[int] = []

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
        the wind is sampled at WIND_RATE_HZ, rotors and cables every physics step."""
        step_sim, client, dt_s = p.stepSimulation, self.client, self.dt_s
        ap_every, wind_every, coll_every = self.ap_every, self.wind_every, self._coll_every
        for _ in range(int(n_steps)):
            k = self._k
            if k % ap_every == 0:
                if self.wind is not None and k % wind_every == 0:
                    self._wind = np.ascontiguousarray(self.wind.sample(self.t_s, self._S[:, 0:3]), dtype=float)
                if self.autopilot is not None:          # drag is computed from the same state, first
                    self.rotors.set_commands(self.autopilot.update(self.t_s, self._snapshot(drag=True)))
                else:
                    self._update_drag()
            self._apply_forces()
            step_sim(client)
            self._k = k = k + 1
            self.t_s = k * dt_s
            self._S_prev = self._S
            self._read()
            if k % coll_every == 0:
                s = self._S
                self._coll.check(client, self.t_s, s[:self.n, 0:3], s[:self.n, 7:10], self._rot()[:self.n, 2, 2])
            if self.gui and k % 10 == 0:
                self._draw_cables()

    def _read(self) -> None:
        """One getBasePositionAndOrientation + getBaseVelocity per body -> self._S (N+1, 13)."""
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
            self._rows[i] = (tuple(pos), tuple(q), tuple(vel), (0.0, 0.0, 0.0))

    def _update_drag(self) -> None:
        """Body-frame drag of all bodies against the local wind (held until the next tick)."""
        drag_kernel(self._S, self._rot(), self._wind, self.rotors.speed_rad_s, self._scale_over_wmax2,
                    self.drag.half_rho_cda, self.drag.rotor_drag_coefficient, self._drag_b)

    def _apply_forces(self) -> None:
        """Rotor lag, cables and the sum of rotor wrench, drag and cable forces (forces_kernel),
        then one world-frame applyExternalForce + applyExternalTorque per body."""
        rt, cb = self.rotors, self.cables
        nsnap = forces_kernel(self._S, self._R, rt._w, rt.alpha, rt.W, self._rp, self._drag_b, self._hook_local_r,
                              self._anchor_local, cb._buf, cb.breaking_n, self._snap, self._ft)
        self._R_ok = True
        if nsnap:
            cb.snap(self._snap)
        c, wf = self.client, p.WORLD_FRAME
        af, at = p.applyExternalForce, p.applyExternalTorque
        for b, (fo, t), row in zip(self.body_ids, self._ft.tolist(), self._rows):
            af(b, -1, fo, row[0], wf, c)
            at(b, -1, t, wf, c)

    # ---------------------------------------------------------------- readout
    def state(self) -> WorldState:
        """Ground-truth snapshot at t_s (arrays are fresh: views into new buffers, never into the
        world's own)."""
        return self._snapshot(drag=False)

    def _snapshot(self, drag: bool) -> WorldState:
        """state(); with drag=True (autopilot ticks) the body drag is updated in the same call."""
        n = self.n
        v3, v4, pl = np.empty((6, n, 3)), np.empty((2, n, 4)), np.empty(10)
        if drag:
            tick_kernel(self._S, self._R, self._S_prev, self._hook_local_r, 1.0 / self.dt_s, self._wind,
                        self.rotors.speed_rad_s, self._scale_over_wmax2, self.drag.half_rho_cda,
                        self.drag.rotor_drag_coefficient, self._drag_b, v3, v4, pl)
            self._R_ok = True
        else:
            state_kernel(self._S, self._rot(), self._S_prev, self._hook_local_r, 1.0 / self.dt_s, self._wind,
                         self.rotors.speed_rad_s, v3, v4, pl)
        return WorldState(t_s=self.t_s, robot_pos_m=v3[0], robot_vel_m_s=v3[1], robot_quat_xyzw=v4[0],
                          robot_omega_rad_s=v3[2], robot_accel_m_s2=v3[3], hook_pos_m=v3[4],
                          payload_pos_m=pl[0:3], payload_vel_m_s=pl[7:10], payload_quat_xyzw=pl[3:7],
                          tension_n=self.cables.tension_n.copy(), attached=self.cables.attached.copy(),
                          wind_m_s=v3[5], rotor_speed_rad_s=v4[1])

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

    def cable_span_m(self, i: int) -> float:
        """Current distance from robot i's cable hook to its anchor on the payload."""
        st = self.state()
        anchor = st.payload_pos_m + self._rot()[self.n] @ self._anchor_local[i]
        return float(np.linalg.norm(anchor - st.hook_pos_m[i]))

    def attach_cable(self, i: int, reach_tolerance: float = 0.01) -> bool:
        """Robot i hooks its cable to the payload - only if the cable reaches: a hook further
        than the cable length (+ reach_tolerance of it) from its anchor cannot be hooked (hooking
        it anyway would start the cord stretched: kilonewtons, a snapped cable). True if hooked."""
        if self.cable_span_m(i) > self.cables.length_m[i] * (1.0 + reach_tolerance):
            return False
        self.cables.attach(i)
        return True

    def fail_motor(self, i: int, motor: int | None = None) -> None:
        """Motor failure on robot i: motor 1..4 (PX4 numbering) or None = all motors."""
        self.rotors.fail(i, motor)

    def hold_robots(self, indices, velocity_m_s=(0.0, 0.0, 0.0)) -> None:
        """Test/diagnostic: move robots kinematically (pinned at their current pose, or at a
        constant velocity); they feel no forces and do no work except through that motion."""
        for i in np.atleast_1d(indices):
            self._held[i] = True
            self._rp[2, i] = 1.0
            self._held_pos[i] = self._S[i, 0:3]
            self._held_quat[i] = self._S[i, 3:7]
            self._held_vel[i] = velocity_m_s
        self._any_held = bool(self._held.any())
        self._read()

    def free_robots(self, indices) -> None:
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
