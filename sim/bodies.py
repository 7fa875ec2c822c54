"""PyBullet bodies of the world: ground, delivery platforms, quadrotors (URDF), payload, and the
low-rate collision counter. Creation only; forces are applied by sim/world.py."""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import pybullet as p
from numba import njit

from mission.schema import Mission, Payload, Platform
from sim.airframe import Airframe

# Collision groups: robots collide with everything (ground, platforms, payload, each other).
ROBOT_FEET_BELOW_COM_M = 0.16  # urdf/quadrotor.urdf collision box bottom below the CoM
ROBOT_HALF_WIDTH_M = 0.23      # urdf/quadrotor.urdf collision box half width (0.46 m box)


def configure_client(client: int, dt_s: float, gravity_m_s2: float) -> None:
    """Engine settings: fixed step, few solver iterations (only contacts use the solver; the
    cables are explicit forces), deterministic pair ordering."""
    p.resetSimulation(physicsClientId=client)
    p.setGravity(0, 0, -gravity_m_s2, physicsClientId=client)
    p.setTimeStep(dt_s, physicsClientId=client)
    p.setPhysicsEngineParameter(fixedTimeStep=dt_s, numSolverIterations=10, numSubSteps=0,
                                deterministicOverlappingPairs=1, physicsClientId=client)


def _no_sleep(client: int, body: int) -> None:
    p.changeDynamics(body, -1, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING,
                     linearDamping=0.0, angularDamping=0.0, physicsClientId=client)


def create_ground(client: int) -> int:
    col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    body = p.createMultiBody(0, col, physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=0.8, physicsClientId=client)
    return body


def create_platform(client: int, plat: Platform) -> int:
    """Static box standing on the ground, top face at size_m[2]."""
    half = [s / 2 for s in plat.size_m]
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.6, 0.55, 0.5, 1], physicsClientId=client)
    body = p.createMultiBody(0, col, vis, basePosition=[plat.center_xy_m[0], plat.center_xy_m[1], half[2]],
                             physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=0.8, physicsClientId=client)
    return body


def payload_half_height_m(payload: Payload) -> float:
    return payload.radius_m if payload.shape == "sphere" else payload.size_m[2] / 2


def payload_hook_local_m(payload: Payload) -> np.ndarray:
    """Hook point in payload body axes: top centre of the box / top of the sphere."""
    return np.array([0.0, 0.0, payload_half_height_m(payload)])


def create_payload(client: int, payload: Payload) -> int:
    """Solid box or sphere (Bullet computes the uniform-density inertia from the shape),
    resting on the ground under start_m unless start_m is higher."""
    if payload.shape == "sphere":
        col = p.createCollisionShape(p.GEOM_SPHERE, radius=payload.radius_m, physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=payload.radius_m, rgbaColor=[0.9, 0.6, 0.1, 1],
                                  physicsClientId=client)
    else:
        half = [s / 2 for s in payload.size_m]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.9, 0.6, 0.1, 1], physicsClientId=client)
    x, y, z = payload.start_m
    z = max(z, payload_half_height_m(payload))
    body = p.createMultiBody(payload.mass_kg, col, vis, basePosition=[x, y, z], physicsClientId=client)
    _no_sleep(client, body)
    p.changeDynamics(body, -1, lateralFriction=0.8, physicsClientId=client)
    return body


def load_quadrotor(client: int, airframe: Airframe, pos_m, yaw_rad: float = 0.0, extra_mass_kg: float = 0.0) -> int:
    """Load urdf/<airframe>.urdf with the file's inertia; check it matches the yaml; add the
    counterweight mass (hung at the CoM: inertia unchanged)."""
    q = p.getQuaternionFromEuler([0, 0, yaw_rad])
    body = p.loadURDF(str(airframe.urdf_path), list(pos_m), q, flags=p.URDF_USE_INERTIA_FROM_FILE,
                      physicsClientId=client)
    info = p.getDynamicsInfo(body, -1, physicsClientId=client)
    mass, inertia = info[0], np.array(info[2])
    if not math.isclose(mass, airframe.mass_kg, rel_tol=1e-6) or not np.allclose(
            inertia, airframe.inertia_kg_m2, rtol=1e-6):
        raise ValueError(f"{airframe.urdf_path.name}: mass {mass} / inertia {inertia.tolist()} disagree with "
                         f"{airframe.name}.yaml ({airframe.mass_kg}, {list(airframe.inertia_kg_m2)})")
    if extra_mass_kg > 0:
        p.changeDynamics(body, -1, mass=airframe.mass_kg + extra_mass_kg, physicsClientId=client)
    _no_sleep(client, body)
    return body


# Payloads whose top face is wider than this (both sides) get one anchor per cable spread over
# the face (a slab lifted by a large swarm); smaller ones have the single hook all cables meet at.
SPREAD_ANCHOR_MIN_WIDTH_M = 1.0


def payload_anchors_local_m(payload: Payload, robot_xy_m: np.ndarray) -> np.ndarray:
    """(N, 3) cable anchor points in payload body axes. Normally all equal the hook (top centre);
    for a box wider than SPREAD_ANCHOR_MIN_WIDTH_M, anchor i is the top-face point under robot i's
    start position (clipped to 95 % of the face)."""
    n = len(robot_xy_m)
    out = np.tile(payload_hook_local_m(payload), (n, 1))
    if payload.shape == "box" and min(payload.size_m[:2]) > SPREAD_ANCHOR_MIN_WIDTH_M:
        half = 0.475 * np.asarray(payload.size_m[:2])
        out[:, :2] = np.clip(np.asarray(robot_xy_m) - np.asarray(payload.start_m[:2]), -half, half)
    return out


def robot_start_positions(mission: Mission, airframe: Airframe) -> np.ndarray:
    """(N, 3) start CoM positions from `Mission.robot_start_positions` (explicit start_m or the
    layout). A robot whose feet would be below the ground, or whose collision box (ROBOT_HALF_WIDTH_M)
    overlaps the payload's or a platform's footprint below its top, is raised to stand on it."""
    out = np.array(mission.robot_start_positions(), dtype=float).reshape(-1, 3)
    feet = ROBOT_FEET_BELOW_COM_M
    boxes = [(pl.center_xy_m, pl.size_m[:2], pl.size_m[2]) for pl in mission.world.platforms]
    pay = mission.payload
    half_h = payload_half_height_m(pay)
    top = max(pay.start_m[2], half_h) + half_h
    size = (2 * pay.radius_m,) * 2 if pay.shape == "sphere" else pay.size_m[:2]
    boxes.append((pay.start_m[:2], size, top))
    floor = np.zeros(len(out))
    for (cx, cy), (sx, sy), top_z in boxes:
        m = ((np.abs(out[:, 0] - cx) < sx / 2 + ROBOT_HALF_WIDTH_M)
             & (np.abs(out[:, 1] - cy) < sy / 2 + ROBOT_HALF_WIDTH_M))   # its collision box overlaps the footprint
        floor[m] = np.maximum(floor[m], top_z)
        low = out[:, 2] < top_z + feet
        edge = np.minimum(sx / 2 - np.abs(out[:, 0] - cx), sy / 2 - np.abs(out[:, 1] - cy))
        bad = np.flatnonzero(low & (np.abs(edge) < ROBOT_HALF_WIDTH_M))
        if len(bad):
            warnings.warn(f"robots {(bad[:8] + 1).tolist()}{' ...' if len(bad) > 8 else ''}: start with the edge of a "
                          f"payload/platform footprint under their {2 * ROBOT_HALF_WIDTH_M} m collision box "
                          f"(centre {np.abs(edge[bad]).min():.3f} m from it): they stand balanced on the edge "
                          f"and tip at take-off; start them clear of it", stacklevel=2)
    out[:, 2] = np.maximum(out[:, 2], floor + feet)
    return out


@njit(cache=True)
def close_pairs(pos_m, radius_m, out):
    """Pairs (i < j) of rows of pos_m (M, 3) at most radius_m apart, written to out (K, 2) in
    lexicographic order; returns their number. Brute force in compiled code: at the check rate
    this beats building a k-d tree (~18 us even for 6 robots) up to hundreds of robots."""
    r2 = radius_m * radius_m
    k = 0
    m = pos_m.shape[0]
    for i in range(m):
        for j in range(i + 1, m):
            dx, dy, dz = pos_m[j, 0] - pos_m[i, 0], pos_m[j, 1] - pos_m[i, 1], pos_m[j, 2] - pos_m[i, 2]
            if dx * dx + dy * dy + dz * dz <= r2:
                if k < out.shape[0]:
                    out[k, 0] = i
                    out[k, 1] = j
                k += 1
    return k


@dataclass
class CollisionEvent:
    t_s: float
    kind: str          # "robot-robot", "robot-ground", "robot-platform", "robot-payload"
    i: int             # robot index
    j: int             # other robot index, or -1


@dataclass
class CollisionCounter:
    """Counts contact events at a low rate: robot pairs closer than two prop-envelope radii
    (compiled brute force, `close_pairs`), and PyBullet contacts of robots with ground/platforms (only when hard: speed at
    this or the previous check above `hard_speed_m_s`, or tilt above `hard_tilt_rad`) or with the
    payload (speed above `payload_speed_m_s` or tilted). An event is counted once when it begins;
    `prime()` records the contacts at the start (standing on the ground is no event)."""
    robot_ids: list[int]
    ground_id: int
    platform_ids: list[int]
    payload_id: int
    envelope_radius_m: float
    hard_speed_m_s: float = 1.0
    payload_speed_m_s: float = 0.3
    hard_tilt_rad: float = math.radians(45)
    count: int = 0
    events: list[CollisionEvent] = field(default_factory=list)
    _pairs: set = field(default_factory=set)
    _touch: set = field(default_factory=set)
    _speed_prev: np.ndarray | None = None

    def __post_init__(self):
        self._pair_buf = np.empty((4 * len(self.robot_ids) + 16, 2), dtype=np.int64)
        self._index = {b: i for i, b in enumerate(self.robot_ids)}
        self._kind = {self.ground_id: "robot-ground", self.payload_id: "robot-payload"}
        self._kind.update({b: "robot-platform" for b in self.platform_ids})

    def _pairs_now(self, pos_m) -> set:
        """Robot pairs closer than two envelope radii, as a set of (i, j), i < j."""
        buf = self._pair_buf
        k = close_pairs(np.ascontiguousarray(pos_m, dtype=float), 2 * self.envelope_radius_m, buf)
        if k > len(buf):                         # (a pile-up) grow and redo
            self._pair_buf = buf = np.empty((k, 2), dtype=np.int64)
            close_pairs(np.ascontiguousarray(pos_m, dtype=float), 2 * self.envelope_radius_m, buf)
        return set(map(tuple, buf[:k].tolist())) if k else set()

    def _touching(self, client: int) -> set:
        touch = set()
        for c in p.getContactPoints(physicsClientId=client):
            a, b = c[1], c[2]
            if a in self._index and b in self._kind:
                touch.add((self._index[a], b))
            elif b in self._index and a in self._kind:
                touch.add((self._index[b], a))
        return touch

    def prime(self, client: int, pos_m: np.ndarray) -> None:
        """Contacts and close pairs existing at the start are not events."""
        self._pairs = self._pairs_now(pos_m)
        self._touch = self._touching(client)

    def check(self, client: int, t_s: float, pos_m: np.ndarray, vel_m_s: np.ndarray, up_z: np.ndarray) -> None:
        pairs = self._pairs_now(pos_m)
        for ij in sorted(pairs - self._pairs):
            self._add(t_s, "robot-robot", ij[0], ij[1])
        self._pairs = pairs
        speed = np.sqrt(np.einsum("ij,ij->i", vel_m_s, vel_m_s))
        prev = speed if self._speed_prev is None else np.maximum(speed, self._speed_prev)
        touch = self._touching(client)
        tilted = up_z < math.cos(self.hard_tilt_rad)
        for i, other in sorted(touch - self._touch):
            kind = self._kind[other]
            limit = self.payload_speed_m_s if kind == "robot-payload" else self.hard_speed_m_s
            if prev[i] > limit or tilted[i]:
                self._add(t_s, kind, i, -1)
        self._touch = touch
        self._speed_prev = speed

    def _add(self, t_s, kind, i, j):
        self.count += 1
        self.events.append(CollisionEvent(float(t_s), kind, int(i), int(j)))
