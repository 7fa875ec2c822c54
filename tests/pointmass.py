"""Point-mass swarm simulator for unit and closed-loop tests of the outer loop (like the authors'
reference simulation, but in 3-D with real cables): robots are double integrators whose
acceleration follows the setpoint through a first-order lag (the autopilot + motors), with an
acceleration limit from the controller's own saturation; gravity is compensated by the
"autopilot" through its hover-thrust estimate (PX4 semantics: thrust = hover mass x (a_sp + g));
that estimate starts at the robot's own mass and, like PX4's estimator, learns any steady
vertical mismatch (a carried cable share), which then scales every commanded acceleration; the payload
hangs on tension-only spring-damper cables and rests on the ground (or a platform) when low.
Sensors are truth + Gaussian noise, with dropouts and a perception range. Vectorised numpy.

Not a test module itself (no test_ prefix); tests import `PointMassSwarm`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightstack.control import make_reference
from flightstack.control.design import robot_mass_kg
from flightstack.control.dissipative import DissipativeController
from flightstack.control.types import Neighbour, Observation
from flightstack.plan import build_plan
from mission.schema import Mission, ReleaseEvent


@dataclass
class Noise:
    gnss_m: float = 0.02
    neighbour_m: float = 0.03
    payload_m: float = 0.05
    tension_n: float = 0.2
    neighbour_dropout: float = 0.0
    payload_dropout: float = 0.0


@dataclass
class Record:
    t_s: list = field(default_factory=list)
    robots_m: list = field(default_factory=list)
    payload_m: list = field(default_factory=list)
    payload_ref_m: list = field(default_factory=list)
    tension_n: list = field(default_factory=list)
    nodes_m: list = field(default_factory=list)

    def arrays(self):
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


class PointMassSwarm:
    """Closed loop: mission -> per-robot DissipativeController + shared reference -> point masses."""

    def __init__(self, mission: Mission, seed: int = 0, noise: Noise | None = None, dt_s: float = 0.005,
                 lag_s: float = 0.08, hover_learning_tau_s: float | None = 8.0, cable_ea_n: float = 8000.0,
                 wind_force_n=(0.0, 0.0, 0.0), controllers=None):
        self.m = mission
        self.n = n = mission.robot_count
        self.rng = np.random.default_rng(seed)
        self.noise = noise or Noise()
        self.dt = dt_s
        self.lag = lag_s
        self.hte_tau = hover_learning_tau_s
        self.g = mission.world.gravity_m_s2
        plans = [build_plan(mission, k) for k in range(1, n + 1)]
        self.design = d = plans[0].design
        self.ctrl = controllers or [DissipativeController(p.mission, p.robot, p.design) for p in plans]
        self.ref = make_reference(plans[0])
        self.ctrl_every = max(1, int(round(1.0 / (mission.controller.control_rate_hz * dt_s))))
        truth = mission.world_truth()       # the physics: the world's masses and cords
        self.mass = np.array([robot_mass_kg(truth, k) for k in range(1, n + 1)])
        self.M = truth.payload.mass_kg
        self.hh = d.half_height_m
        self.hb = d.hook_below_m
        self.L = np.array([truth.robot(k).cable_length_m for k in range(1, n + 1)])
        self.k_c = cable_ea_n / self.L
        m_red = self.mass * self.M / (self.mass + self.M)
        self.c_c = 2 * 0.3 * np.sqrt(self.k_c * m_red)
        self.wind = np.asarray(wind_force_n, dtype=float)
        # initial state: payload on the ground, robots at the design radius just below taut
        p0 = np.array(mission.payload.start_m, dtype=float)
        p0[2] = max(p0[2], self.hh)
        self.P = p0.copy()
        self.PV = np.zeros(3)
        az = d.azimuth_rad
        r = np.array([p.design.radius_m[p.index] for p in plans])        # each robot's own slot
        v = np.array([p.design.vertical_m[p.index] for p in plans])
        self.X = np.stack([p0[0] + r * np.cos(az), p0[1] + r * np.sin(az),
                           p0[2] + self.hh + v + self.hb - 0.3], axis=1)
        self.V = np.zeros((n, 3))
        self.A = np.zeros((n, 3))
        self.hover_mass = self.mass.copy()  # the autopilot's hover-thrust estimate, as a mass
        self.a_sp = np.zeros((n, 3))
        self.attached = np.array([mission.robot(k).attached for k in range(1, n + 1)])
        self.active = self.attached.copy()  # robots flying the formation law
        self.clear_target = {}
        self.t = 0.0
        self.tension = np.zeros(n)
        self.cable_dir = np.tile([0.0, 0.0, -1.0], (n, 1))
        self.nodes = np.full((n, 3), np.nan)
        self.outputs = [None] * n
        self.rec = Record()
        self._step = 0
        self._events = sorted([e for e in mission.events if isinstance(e, ReleaseEvent)], key=lambda e: e.t_s)

    # -- physics -----------------------------------------------------------------------
    def _cable_forces(self):
        hook = self.X - [0.0, 0.0, self.hb]
        ph = self.P + [0.0, 0.0, self.hh]
        d = ph - hook
        dist = np.linalg.norm(d, axis=1)
        u = d / np.maximum(dist, 1e-9)[:, None]
        stretch = dist - self.L
        rate = np.einsum("ij,ij->i", self.PV - self.V, u)
        t = np.maximum(0.0, self.k_c * stretch + self.c_c * rate) * ((stretch > 0) & self.attached)
        self.tension = t
        self.cable_dir = u
        return t[:, None] * u          # force on robots (towards the payload)

    def _physics(self):
        dt = self.dt
        fr = self._cable_forces()
        # autopilot: first-order lag to the setpoint; HTE-like learning of steady vertical errors
        self.A += (self.a_sp - self.A) * (dt / self.lag)
        # PX4 semantics: thrust = hover mass x (a_sp + g e_z); the hover mass is what the
        # hover-thrust estimator has learned (robot + steady cable share), so it scales every
        # commanded acceleration, horizontal too
        thrust = self.hover_mass[:, None] * (self.A + [0.0, 0.0, self.g])
        acc = (thrust + fr + self.wind) / self.mass[:, None] - [0.0, 0.0, self.g]
        if self.hte_tau:
            self.hover_mass += self.hover_mass * (self.a_sp[:, 2] - acc[:, 2]) / self.g * dt / self.hte_tau
        self.V += acc * dt
        self.X += self.V * dt
        fp = -fr.sum(axis=0) + [0.0, 0.0, -self.M * self.g]
        ground = self._support_height()
        pen = ground + self.hh - self.P[2]
        if pen > 0:     # ground/platform contact: stiff spring-damper + friction
            fn = 2e4 * pen - 400.0 * self.PV[2]
            fp[2] += max(fn, 0.0)
            fp[:2] += -min(max(fn, 0.0) * 0.6, 200.0) * np.tanh(self.PV[:2] / 0.05)
        self.PV += fp / self.M * dt
        self.P += self.PV * dt

    def _support_height(self) -> float:
        for pl in self.m.world.platforms:
            cx, cy = pl.center_xy_m
            if abs(self.P[0] - cx) <= pl.size_m[0] / 2 and abs(self.P[1] - cy) <= pl.size_m[1] / 2:
                return pl.top_z_m
        return 0.0

    # -- sensing + control -----------------------------------------------------------------
    def observation(self, i: int) -> Observation:
        nz, rng = self.noise, self.rng
        pos = self.X[i] + rng.normal(0, nz.gnss_m, 3)
        vel = self.V[i] + rng.normal(0, nz.gnss_m, 3)
        others = np.delete(np.arange(self.n), i)
        rel = self.X[others] - self.X[i]
        rng_m = self.ctrl[i].range_m if hasattr(self.ctrl[i], "range_m") else 8.0
        seen = (np.linalg.norm(rel[:, :2], axis=1) <= rng_m) & (rng.random(others.size) >= nz.neighbour_dropout)
        nbs = [Neighbour(int(j) + 1, self.X[j] + rng.normal(0, nz.neighbour_m, 3), self.V[j] + rng.normal(0, 0.05, 3))
               for j in others[seen]]
        pay = pay_v = None
        if rng.random() >= nz.payload_dropout:
            pay = self.P + rng.normal(0, nz.payload_m, 3)
            pay_v = self.PV + rng.normal(0, 0.05, 3)
        f = None
        if self.attached[i]:
            tmag = max(0.0, self.tension[i] + rng.normal(0, nz.tension_n))
            f = tmag * self.cable_dir[i]
        return Observation(t_s=self.t, position_m=pos, velocity_m_s=vel, neighbours=nbs,
                           payload_position_m=pay, payload_velocity_m_s=pay_v, cable_force_n=f,
                           attached=bool(self.attached[i]))

    def _control(self):
        ref = self.ref_sample = self.ref.sample(self.t)
        for i in range(self.n):
            if self.active[i]:
                out = self.ctrl[i].compute(self.observation(i), ref)
                self.a_sp[i] = out.acceleration_m_s2
                self.nodes[i] = out.virtual_node_m
                self.outputs[i] = out
            else:   # released: fly clear on a PD to its clear point (what the agent does)
                tgt = self.clear_target.get(i, self.X[i])
                a = 1.0 * (tgt - self.X[i]) - 1.8 * self.V[i]
                self.a_sp[i] = np.clip(a, -3.0, 3.0)
                self.nodes[i] = np.nan

    def release(self, i: int, clear_distance_m: float = 14.0, climb_m: float = 3.0) -> None:
        """Robot index i opens its gripper and flies clear, radially away from the payload."""
        self.attached[i] = False
        self.active[i] = False
        out = self.X[i, :2] - self.P[:2]
        out /= max(np.linalg.norm(out), 1e-6)
        self.clear_target[i] = np.array([*(self.X[i, :2] + clear_distance_m * out), self.X[i, 2] + climb_m])

    def run(self, duration_s: float, record_every_s: float = 0.1) -> dict:
        rec_every = max(1, int(round(record_every_s / self.dt)))
        n_steps = int(round(duration_s / self.dt))
        for _ in range(n_steps):
            while self._events and self._events[0].t_s <= self.t:
                self.release(self._events.pop(0).robot - 1)
            if self._step % self.ctrl_every == 0:
                self._control()
            self._physics()
            self.t += self.dt
            self._step += 1
            if self._step % rec_every == 0:
                r = self.rec
                r.t_s.append(self.t)
                r.robots_m.append(self.X.copy())
                r.payload_m.append(self.P.copy())
                r.payload_ref_m.append(self.ref_sample.payload_ref_m.copy())
                r.tension_n.append(self.tension.copy())
                r.nodes_m.append(self.nodes.copy())
        return self.rec.arrays()


def make_mission(n: int = 4, mass_kg: float = 4.0, cable_m: float = 2.5, ring_m: float = 1.4,
                 goals=None, events=(), controller=None, robots_list=None, sensors=None, **top):
    """A small mission dict -> Mission for the point-mass tests (transport starts at 1 s)."""
    from mission.loader import parse_mission
    robots = {"count": n, "ring_radius_m": ring_m, "defaults": {"cable_length_m": cable_m}}
    if robots_list is not None:
        robots["list"] = robots_list
    ctrl = {"transport_start_s": 1.0, "max_speed_m_s": 1.0, "max_accel_m_s2": 0.5}
    ctrl.update(controller or {})
    d = dict(name="pointmass", payload={"mass_kg": mass_kg, "size_m": [0.35, 0.35, 0.25]},
             robots=robots, controller=ctrl, duration_s=500, events=list(events),
             goals=goals if goals is not None else [{"type": "lift", "altitude_m": 5.0},
                                                    {"type": "hold", "duration_s": 400}])
    if sensors:
        d["sensors"] = sensors
    d.update(top)
    return parse_mission(d)
