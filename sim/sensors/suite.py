"""SensorSuite: all robots' LiDAR, payload camera and load cell, batched, from ground truth.

    suite = SensorSuite(mission, rng)                 # geometric LiDAR (mission.sensors.mode)
    suite = SensorSuite(mission, rng, bullet=(world.client, world.robot_ids))   # raycast LiDAR
    frames = suite.sample(world.state(), [bank.estimate(i) for i in range(n)])  # index i = robot i
    suite.set_dropout(i, until_t_s)                   # mission event "perception_dropout"

Every vector in a frame is relative to the robot, in its local-level frame obtained by
de-rotating the body-frame measurement with the robot's own attitude estimate
(`VehicleEstimate.quaternion_wxyz`; None -> perfect de-rotation). During a perception dropout
the robot's frame has `lidar = None` and `payload = None` (no message from those drivers); the load
cell keeps reporting. The LiDAR runs at `lidar_rate_hz` (default: every call in geometric mode,
10 Hz - the MID360's frame rate - in raycast mode); frames between scans have `lidar = None`.
Camera and load cell report on every call. `suite.rate_hz` (= mission.sensors.rate_hz) tells the
runner how often to call `sample` (None: every control tick).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from protocol.messages import LidarScan, PayloadDetection, SensorFrame, TensionReading
from mission.schema import Mission
from sim.airframe import load_airframe
from sim.autopilot.api import SwarmEstimates, VehicleEstimate
from sim.bodies import payload_anchors_local_m, robot_start_positions
from sim.sensors.camera import CameraParams
from sim.sensors.kernels import camera_and_load_cells, derotation
from sim.sensors.lidar import LidarParams, geometric_scan, raycast_scan
from sim.sensors.load_cell import LoadCellParams
from sim.state import WorldState

RAYCAST_DEFAULT_RATE_HZ = 10.0


def quat_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w; normalised here) -> (..., 3, 3) rotation matrices, as
    scipy's Rotation.from_quat(q).as_matrix() (the test checks) without its per-call overhead.
    Used for the payload's attitude; the robots' come from kernels.derotation."""
    q = np.asarray(q, dtype=float)
    q = q / np.sqrt(np.einsum("...i,...i->...", q, q))[..., None]
    if q.shape == (4,):                # one quaternion (the payload's, every frame): the same
        return _one_matrix(*q.tolist())   # operations in Python floats, without ~20 numpy calls
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz, ww = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = xx - yy - zz + ww
    m[..., 1, 0] = 2 * (xy + zw)
    m[..., 2, 0] = 2 * (xz - yw)
    m[..., 0, 1] = 2 * (xy - zw)
    m[..., 1, 1] = -xx + yy - zz + ww
    m[..., 2, 1] = 2 * (yz + xw)
    m[..., 0, 2] = 2 * (xz + yw)
    m[..., 1, 2] = 2 * (yz - xw)
    m[..., 2, 2] = -xx - yy + zz + ww
    return m


def _one_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """`quat_xyzw_to_matrix` of one normalised quaternion, element by element in the same order."""
    xx, yy, zz, ww = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return np.array(((xx - yy - zz + ww, 2 * (xy - zw), 2 * (xz + yw)),
                     (2 * (xy + zw), -xx + yy - zz + ww, 2 * (yz - xw)),
                     (2 * (xz - yw), 2 * (yz + xw), -xx - yy + zz + ww)))


def same_inputs(a: WorldState, a_est: SwarmEstimates | None, b: WorldState, b_est: SwarmEstimates | None) -> bool:
    """Bit for bit the same inputs of `SensorSuite.sample` (every WorldState field it reads, the
    estimates' attitudes): then `sample` draws the same frames from the same random state. NaNs
    compare by their bits. Keep in step with `sample`."""
    if float(a.t_s) != float(b.t_s):
        return False
    if a is not b:                      # one snapshot is the same inputs
        for x, y in ((a.robot_pos_m, b.robot_pos_m), (a.robot_quat_xyzw, b.robot_quat_xyzw),
                     (a.payload_pos_m, b.payload_pos_m), (a.payload_quat_xyzw, b.payload_quat_xyzw),
                     (a.hook_pos_m, b.hook_pos_m), (a.tension_n, b.tension_n), (a.attached, b.attached)):
            if not _same_array(x, y):
                return False
    if a_est is None or b_est is None:
        return a_est is None and b_est is None
    return _same_array(a_est.quaternion_wxyz, b_est.quaternion_wxyz)


def _same_array(x, y) -> bool:
    x, y = np.asarray(x), np.asarray(y)
    return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


class SensorSuite:
    """Simulated sensors of every robot (see module docstring)."""

    def __init__(self, mission: Mission, rng: np.random.Generator, *, bullet=None,
                 lidar_rate_hz: float | None = None, points_per_target: int = 6,
                 camera_max_range_m: float = 25.0, swivel_noise_deg: float = 1.0,
                 ray_az_step_deg: float = 2.0, ray_el_step_deg: float = 4.0):
        s = mission.sensors
        self.n = n = mission.robot_count
        self.mode = s.mode
        self.rate_hz = s.rate_hz          # frames per second the runner should sample at (None: every tick)
        self.range_m = np.array([mission.robot(k).perception_range_m or s.lidar_range_m
                                 for k in range(1, n + 1)], dtype=float)
        self.lidar = LidarParams(fov_deg=tuple(s.lidar_fov_deg), noise_m=s.lidar_noise_m, dropout=s.lidar_dropout,
                                 points_per_target=points_per_target, ray_az_step_deg=ray_az_step_deg,
                                 ray_el_step_deg=ray_el_step_deg)
        self.camera = CameraParams(bearing_noise_deg=s.camera_noise_bearing_deg,
                                   distance_noise_frac=s.camera_noise_distance_frac,
                                   miss_rate=s.camera_miss_rate, max_range_m=camera_max_range_m)
        self.load_cell = LoadCellParams(noise_n=s.load_cell_noise_n, direction_noise_deg=swivel_noise_deg)
        # Cable anchors on the payload (payload body axes), as sim.world places them: the top-centre
        # hook, or spread over a wide slab's top face under each robot's start position.
        start = robot_start_positions(mission, load_airframe(mission.robot(1).airframe))
        self._anchor_local = payload_anchors_local_m(mission.payload, start[:, :2])
        self._rng = np.random.default_rng(rng.integers(0, 2 ** 63))
        self._bullet = None
        if bullet is not None:
            self.attach_bullet(*bullet)
        if lidar_rate_hz is None and self.mode == "raycast":
            lidar_rate_hz = RAYCAST_DEFAULT_RATE_HZ
        self.lidar_period_s = 0.0 if not lidar_rate_hz else 1.0 / float(lidar_rate_hz)
        self._next_lidar_t = -np.inf
        self._frame = 0
        self._dropout_until = np.full(n, -np.inf)

    def attach_bullet(self, client_id: int, robot_body_ids) -> None:
        """PyBullet client and the robots' body ids (index i = robot i), for raycast mode."""
        ids = list(robot_body_ids)
        if len(ids) != self.n:
            raise ValueError(f"raycast LiDAR needs {self.n} robot body ids, got {len(ids)}")
        self._bullet = (int(client_id), ids)

    def set_dropout(self, i: int, until_t_s: float) -> None:
        """Robot i (0-based) gets no LiDAR and camera messages until until_t_s."""
        if not 0 <= i < self.n:
            raise ValueError(f"robot index {i} out of range 0..{self.n - 1}")
        self._dropout_until[i] = max(self._dropout_until[i], float(until_t_s))

    @property
    def portable(self) -> bool:
        """The suite can sample in another process from `SenseInputs` alone (geometric LiDAR: no
        PyBullet query; raycast mode casts rays in this process's PyBullet client)."""
        return self.mode != "raycast"

    def checkpoint(self) -> tuple:
        """Everything `sample` changes (the random stream, the LiDAR schedule), for `restore`:
        a sample taken ahead on inputs that turned out stale is undone and taken again."""
        return (self._rng.bit_generator.state, self._next_lidar_t, self._frame)

    def restore(self, cp: tuple) -> None:
        self._rng.bit_generator.state, self._next_lidar_t, self._frame = cp

    def _derotation(self, state: WorldState, estimates: SwarmEstimates | Sequence[VehicleEstimate | None] | None):
        """(R_true (N,3,3), derot (N,3,3) = R_est R_true^T)."""
        q_true = np.ascontiguousarray(state.robot_quat_xyzw, dtype=float)
        if estimates is None:                      # no estimate: the kernel's perfect de-rotation, exactly I
            r_true, _ = derotation(q_true, np.full((len(q_true), 4), np.nan))
            return r_true, np.broadcast_to(np.eye(3), r_true.shape)
        if isinstance(estimates, SwarmEstimates):
            q = np.ascontiguousarray(estimates.quaternion_wxyz, dtype=float)
        else:
            q = np.array([(e.quaternion_wxyz if e is not None else (np.nan,) * 4) for e in estimates], dtype=float)
        return derotation(q_true, q.reshape(-1, 4))

    def _camera_and_load_cells(self, pos, body_z, derot, pay, anchor, state, rng):
        """Every robot's camera detection and load-cell reading (models: camera.py, load_cell.py):
        the random draws in two calls (miss, then one normal stream split into the bearing,
        distance, tension and direction noise) and the arithmetic in one compiled call
        (`kernels.camera_and_load_cells`)."""
        n, cam, lc = self.n, self.camera, self.load_cell
        miss = rng.random(n) < cam.miss_rate
        g = rng.standard_normal(6 * n)
        att = np.asarray(state.attached, dtype=bool)
        det, bearing, dist, ten, cdir = camera_and_load_cells(
            np.ascontiguousarray(pay[None, :] - pos, dtype=float), math.radians(cam.bearing_noise_deg) * g[:2 * n].reshape(n, 2),
            cam.distance_noise_frac * g[2 * n:3 * n], miss, np.ascontiguousarray(body_z),
            math.sin(math.radians(0.5 * cam.fov_deg - 90.0)), float(cam.min_range_m), float(cam.max_range_m),
            np.ascontiguousarray(derot, dtype=float),
            np.ascontiguousarray(np.asarray(anchor, dtype=float) - np.asarray(state.hook_pos_m, dtype=float)),
            math.radians(lc.direction_noise_deg) * g[4 * n:].reshape(n, 2), lc.noise_n * g[3 * n:4 * n],
            np.ascontiguousarray(state.tension_n, dtype=float), att)
        return det, bearing, dist, ten, cdir, att

    def sample(self, state: WorldState,
               estimates: SwarmEstimates | Sequence[VehicleEstimate | None] | None = None,
               bullet: tuple[int, Sequence[int]] | None = None) -> list[SensorFrame]:
        """One SensorFrame per robot from the ground-truth state. estimates: the autopilots'
        attitude estimates for the de-rotation (AutopilotBank.estimates(), or one VehicleEstimate
        per robot, None entries = perfect), None = perfect de-rotation. bullet: attach_bullet's
        arguments."""
        if bullet is not None:
            self.attach_bullet(*bullet)
        n, t = self.n, float(state.t_s)
        if len(state.robot_pos_m) != n:
            raise ValueError(f"state has {len(state.robot_pos_m)} robots, the suite {n}")
        pos = np.asarray(state.robot_pos_m, dtype=float)
        r_true, derot = self._derotation(state, estimates)
        body_z = r_true[:, :, 2]
        rng = self._rng
        scans = None
        if t >= self._next_lidar_t - 1e-9:
            nxt = self._next_lidar_t + self.lidar_period_s
            self._next_lidar_t = nxt if t < nxt else t + self.lidar_period_s   # no drift, no burst
            if self.mode == "raycast":
                if self._bullet is None:
                    raise ValueError("sensors.mode 'raycast' needs the PyBullet client and robot body ids: "
                                     "SensorSuite(mission, rng, bullet=(client_id, robot_body_ids))")
                scans = raycast_scan(self._bullet[0], self._bullet[1], pos, r_true, derot, self.range_m,
                                     self.lidar, rng, self._frame)
            else:
                scans = geometric_scan(pos, body_z, derot, self.range_m, self.lidar, rng)
            self._frame += 1
        pay = np.asarray(state.payload_pos_m, dtype=float)
        anchor = pay + self._anchor_local @ quat_xyzw_to_matrix(state.payload_quat_xyzw).T
        det, bearing, dist, ten, cdir, att = self._camera_and_load_cells(pos, body_z, derot, pay, anchor, state, rng)
        dropped = (t < self._dropout_until).tolist()
        # Python scalars and row views once for the whole swarm (same values as float()/bool() each).
        ten_l, att_l, det_l, dist_l = ten.tolist(), att.tolist(), det.tolist(), dist.tolist()
        cdir_l, bear_l, range_l = list(cdir), list(bearing), self.range_m.tolist()
        frames = []
        for i in range(n):       # positional arguments: SensorFrame(t_s, lidar, payload, tension)
            tension = TensionReading(t, ten_l[i], cdir_l[i], att_l[i])
            if dropped[i]:
                frames.append(SensorFrame(t, None, None, tension))
                continue
            frames.append(SensorFrame(t, None if scans is None else LidarScan(t, scans[i], range_l[i]),
                                      PayloadDetection(t, True, bear_l[i], dist_l[i]) if det_l[i]
                                      else PayloadDetection(t, False), tension))
        return frames
