"""Tension-only cables between the robots' hooks and the payload hook (batched numpy).

Each cable i is a massless spring-damper that acts ONLY in tension:

    d_i = |p_payload_hook - p_hook_i|,  stretch e_i = d_i - L_i,  rate de_i/dt = (v_rel . u_i)
    T_i = max(0, k_i e_i + c_i de_i/dt)  if e_i > 0 and cable i is attached,  else 0
    k_i = EA / L_i,  c_i = 2 zeta sqrt(k_i m_red)

The force T_i u_i pulls robot i towards the payload hook and -T_i u_i pulls the payload hook
towards robot i. There is no force when the ends are closer than L_i (slack), the damper only
acts while taut, and the total can never push (clamped at 0). See docs/PHYSICS.md for the
choice of this construction over PyBullet point-to-point constraints (`make_rod_cable`, kept here
only as the comparison baseline the tests use).
"""
from __future__ import annotations

import numpy as np

# Braided nylon cord, ~3 mm: E ~ 3 GPa on ~8 mm^2 effective area gives EA ~ 2.5e4 N, i.e.
# EA/L ~ 1.2e4 N/m for the paper's 2.02 m cables (1e4 N/m class for 2-4 m).
NYLON_EA_N = 2.5e4
# Breaking strength of that cord (~200 kg): a cable loaded beyond it snaps and stays released.
CABLE_BREAKING_N = 2000.0
# Damping ratio of one cable's axial mode (nylon has a few % loss factor; knots, hooks and the
# braid's internal friction add more). Only active while the cable is taut.
CABLE_DAMPING_RATIO = 0.1


class CableSet:
    """N cables, robot i's hook to the single payload hook."""

    def __init__(self, lengths_m, robot_mass_kg, payload_mass_kg: float, dt_s: float, attached=None,
                 ea_n: float = NYLON_EA_N, damping_ratio: float = CABLE_DAMPING_RATIO,
                 breaking_n: float = CABLE_BREAKING_N):
        lengths = np.asarray(lengths_m, dtype=float).reshape(-1)
        n = lengths.size
        if np.any(lengths <= 0):
            raise ValueError("cable lengths must be > 0")
        # One buffer, rows: k_att, c_att/dt, length, previous end distance, tension, stretch (the
        # world's force kernel takes it as one argument); the attributes are views, updated in place.
        self._buf = np.zeros((6, n))
        self._buf[2] = lengths
        self._k_att, self._c_att_dt, self.length_m, self._dist_prev, self.tension_n, self.stretch_m = self._buf
        self._have_prev = False
        self.n = n
        self.ea_n = float(ea_n)
        self.k_n_m = self.ea_n / self.length_m
        m_r = np.broadcast_to(np.asarray(robot_mass_kg, dtype=float), (n,))
        m_red = m_r * payload_mass_kg / (m_r + payload_mass_kg)
        self.c_n_s_m = 2.0 * damping_ratio * np.sqrt(self.k_n_m * m_red)
        self.attached = np.ones(n, dtype=bool) if attached is None else np.asarray(attached, dtype=bool).copy()
        self.dt_s = float(dt_s)
        self.breaking_n = float(breaking_n)
        self.snapped = np.zeros(n, dtype=bool)
        self._gains()

    def _gains(self) -> None:
        self._k_att[:] = self.k_n_m * self.attached
        self._c_att_dt[:] = self.c_n_s_m * self.attached / self.dt_s

    def release(self, i: int) -> None:
        """Gripper of robot i opens: no tension from the next force evaluation on."""
        self.attached[i] = False
        self._gains()

    def attach(self, i: int) -> None:
        """Robot i hooks its cable to the payload (a joining robot)."""
        self.attached[i] = True
        self._gains()

    def snap(self, mask: np.ndarray) -> None:
        """Cords loaded beyond breaking_n (mask (N,) bool) snap: released for good."""
        self.snapped |= mask
        self.attached[mask] = False
        self._gains()

    def reset_rate(self, hook_m: np.ndarray, payload_hook_m) -> None:
        """Set the end-to-end distances the next `forces` call differentiates against."""
        d = payload_hook_m - hook_m
        self._dist_prev[:] = np.sqrt(np.einsum("ij,ij->i", d, d))
        self.stretch_m[:] = self._dist_prev - self.length_m
        self._have_prev = True

    def forces(self, hook_m: np.ndarray, payload_hook_m: np.ndarray) -> np.ndarray:
        """World-frame force on each robot's hook (N, 3); the payload gets minus each of them.
        Called once per physics step of dt_s: the stretch rate is the backward difference of
        the end distance, which for PyBullet's semi-implicit Euler step equals the rate from the
        current end velocities. Updates `tension_n` and `stretch_m`."""
        d = payload_hook_m - hook_m
        dist = np.sqrt(np.add.reduce(d * d, 1))
        stretch = dist - self.length_m
        prev = self._dist_prev if self._have_prev else dist
        t = self._k_att * stretch + self._c_att_dt * (dist - prev)
        t *= stretch > 0.0
        np.maximum(t, 0.0, out=t)
        if np.maximum.reduce(t) > self.breaking_n:          # overloaded cords snap (and stay released)
            snap = t > self.breaking_n
            self.snap(snap)
            t[snap] = 0.0
        self._dist_prev[:] = dist
        self.tension_n[:] = t
        self.stretch_m[:] = stretch
        self._have_prev = True
        return (t / np.maximum(dist, 1e-9))[:, None] * d

    def elastic_energy_j(self) -> float:
        """Spring energy stored in the taut, attached cables (for energy checks)."""
        e = np.where((self.stretch_m > 0) & self.attached, self.stretch_m, 0.0)
        return float(0.5 * np.sum(self.k_n_m * e * e))

    def omega_max_rad_s(self, payload_mass_kg: float) -> float:
        """Highest axial frequency: all attached cables in parallel on the payload."""
        return float(np.sqrt(np.sum(self.k_n_m[self.attached]) / payload_mass_kg))


def make_rod_cable(client: int, body_a: int, pivot_a_local, body_b: int, pivot_b_local,
                   length_m: float, rod_mass_kg: float = 0.05) -> tuple[int, int, int]:
    """The rejected alternative: a rod of length L with a point-to-point (ball) joint at each
    end. It holds the ends at distance L in both directions, i.e. it pushes when the ends are
    pressed together. Returns (rod body id, constraint a, constraint b). The rod is created
    along the current line between the two pivots (which must be L apart)."""
    import pybullet as p

    pa, qa = p.getBasePositionAndOrientation(body_a, physicsClientId=client)
    pb, qb = p.getBasePositionAndOrientation(body_b, physicsClientId=client)
    wa = np.array(p.multiplyTransforms(pa, qa, pivot_a_local, (0, 0, 0, 1))[0])
    wb = np.array(p.multiplyTransforms(pb, qb, pivot_b_local, (0, 0, 0, 1))[0])
    axis = wb - wa
    if abs(np.linalg.norm(axis) - length_m) > 1e-3:
        raise ValueError("make_rod_cable: pivots must be length_m apart")
    z = axis / np.linalg.norm(axis)
    # quaternion rotating +z onto the rod axis
    c = np.cross([0.0, 0.0, 1.0], z)
    s = np.linalg.norm(c)
    q = (0, 0, 0, 1) if s < 1e-9 else tuple(np.append(c / s * np.sin(np.arctan2(s, z[2]) / 2), np.cos(np.arctan2(s, z[2]) / 2)))
    col = p.createCollisionShape(p.GEOM_CAPSULE, radius=0.005, height=length_m, physicsClientId=client)
    rod = p.createMultiBody(rod_mass_kg, col, basePosition=((wa + wb) / 2).tolist(), baseOrientation=q,
                            physicsClientId=client)
    p.setCollisionFilterGroupMask(rod, -1, 0, 0, physicsClientId=client)
    half = [0.0, 0.0, length_m / 2]
    ca = p.createConstraint(body_a, -1, rod, -1, p.JOINT_POINT2POINT, [0, 0, 0], list(pivot_a_local),
                            [0.0, 0.0, -length_m / 2], physicsClientId=client)
    cb = p.createConstraint(body_b, -1, rod, -1, p.JOINT_POINT2POINT, [0, 0, 0], list(pivot_b_local),
                            half, physicsClientId=client)
    p.changeConstraint(ca, maxForce=1e6, physicsClientId=client)
    p.changeConstraint(cb, maxForce=1e6, physicsClientId=client)
    return rod, ca, cb
