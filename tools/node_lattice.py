"""The node springs of a mission's designed formation as a static lattice: is the design an
equilibrium, and is it a stable one?

    PYTHONPATH=. python tools/node_lattice.py MISSION [MISSION ...] [--inner-m 10]

For the node layer as the law builds it at the design (the nodes on the design cable lines; the
node-node edges where the design *hooks* are within the perception range; each node's centre edge
at its centre rest length; k_ij, k_track the mission's), with one node-layer rest length l_ij(0)
(the law as is) and with `node_rest_map` (mapped rest lengths, corrected centre rest lengths):
the radial residual force at the design by start radius, the summed magnitude of the edge forces
on an inner node (the lattice's preload), and the eigenvalues of the stiffness matrix (the Hessian
of the springs' energy, N/m): a negative one is a mode the springs drive away from the design
(a compressed lattice buckles). Ignores k_d (a positive per-robot scale: the signs hold), the
dampers, the cables and the vertical."""
from __future__ import annotations

import argparse

import numpy as np

from flightstack.control.design import formation_design, mapped_rest_design
from flightstack.control.dissipative import resolve_gains
from mission.loader import load_mission


def lattice(q, edges, rest, centre, k, k0):
    n = len(q)
    H = np.zeros((2 * n, 2 * n))
    F = np.zeros_like(q)
    pre = np.zeros(n)
    for (i, j), l0 in zip(edges, rest):
        d = q[i] - q[j]
        L = float(np.linalg.norm(d))
        u = d / L
        B = k * (np.outer(u, u) + (1.0 - l0 / L) * (np.eye(2) - np.outer(u, u)))
        for a, b, s in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            H[2 * a:2 * a + 2, 2 * b:2 * b + 2] += s * B
        f = -k * (1.0 - l0 / L) * d
        F[i] += f
        F[j] -= f
        pre[i] += abs(k * (L - l0))
        pre[j] += abs(k * (L - l0))
    for i in range(n):
        L = float(np.linalg.norm(q[i]))
        if L < 1e-6:
            H[2 * i:2 * i + 2, 2 * i:2 * i + 2] += k0 * np.eye(2)
            continue
        u = q[i] / L
        H[2 * i:2 * i + 2, 2 * i:2 * i + 2] += k0 * (np.outer(u, u) + (1.0 - centre[i] / L) * (np.eye(2) - np.outer(u, u)))
        F[i] += -k0 * (L - centre[i]) * u
    return np.linalg.eigvalsh(H), F, pre


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("missions", nargs="+")
    ap.add_argument("--inner-m", type=float, default=10.0)
    a = ap.parse_args()
    for path in a.missions:
        m = load_mission(path)
        g = resolve_gains(m, 1)
        k, k0 = g["k_ij"], g["k_track"]
        d = formation_design(m, k, k0)
        rng = float(m.robot(1).perception_range_m or m.sensors.lidar_range_m)
        rise = d.node_offset_m - d.half_height_m
        r, az = d.radius_m, d.azimuth_rad
        R = r * rise / d.vertical_m
        q = np.stack([R * np.cos(az), R * np.sin(az)], axis=1)
        xy = np.stack([r * np.cos(az), r * np.sin(az)], axis=1)
        rd = np.linalg.norm(xy[:, None] - xy[None], axis=2)
        edges = [(i, j) for i in range(d.n) for j in range(i + 1, d.n) if rd[i, j] <= rng]
        ell, cable, rise_m, centre_m = mapped_rest_design(m, k, k0, rng)

        def node(p):
            rho = min(float(np.linalg.norm(p)), 0.8 * cable)
            return p * rise_m / np.sqrt(cable ** 2 - rho ** 2)
        mapped = []
        for i, j in edges:
            e = xy[i] - xy[j]
            e = 0.5 * ell * e / np.linalg.norm(e)
            c = 0.5 * (xy[i] + xy[j])
            mapped.append(float(np.linalg.norm(node(c + e) - node(c - e))))
        inner = r < a.inner_m
        u = q / np.maximum(np.linalg.norm(q, axis=1), 1e-9)[:, None]
        print(f"{path}: {d.n} robots, {len(edges)} edges, l_ij(0) {d.l_ij0_m:.2f} m, node/hook scale "
              f"{np.min(R / np.maximum(r, 1e-9)):.2f}-{np.max(R / np.maximum(r, 1e-9)):.2f}")
        for label, rest, centre in (("one rest length", [d.l_ij0_m] * len(edges), d.node_centre_rest_m),
                                    (f"node_rest_map (hooks {ell:.2f} m)", mapped, centre_m)):
            ev, F, pre = lattice(q, edges, rest, centre, k, k0)
            fr = np.sum(F * u, axis=1)
            bands = " ".join(f"{lo:.0f}-{lo + 5:.0f} m {np.median(fr[(r >= lo) & (r < lo + 5)]):+.1f}"
                             for lo in np.arange(0, r.max() + 1e-9, 5.0) if np.any((r >= lo) & (r < lo + 5)))
            print(f"  {label}: stiffness min {ev[0]:+.2f} N/m, {np.sum(ev < 0)} negative of {len(ev)}; inner node "
                  f"preload (sum |edge force|) median {np.median(pre[inner]):.0f} N; radial residual by start "
                  f"radius (N, median): {bands}")


if __name__ == "__main__":
    main()
