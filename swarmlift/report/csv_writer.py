"""timeseries.csv: long format, one row per recorded sample and entity (robot<k> or payload).

Robot rows carry the flight stack's reference (ref_*), virtual node (node_*), cable tension and
the agent's mode; payload rows leave those empty except ref_* (the payload reference) and
tension_n (the sum over cables). Numbers are written with 4 decimals (0.1 mm / 0.1 mN).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from swarmlift.report.recorder import FlightData

COLUMNS = ["t_s", "entity", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s",
           "ref_x_m", "ref_y_m", "ref_z_m", "node_x_m", "node_y_m", "node_z_m", "tension_n", "mode", "attached"]


def read_timeseries_csv(path: Path) -> dict[str, list[dict[str, str]]]:
    """The file's rows (as text, columns by name) grouped by entity, in file order: what the
    analysis tools read back."""
    rows: dict[str, list[dict[str, str]]] = {}
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            rows.setdefault(r["entity"], []).append(r)
    return rows


def _f(x: float) -> str:
    return "" if not np.isfinite(x) else f"{x:.4f}"


def write_timeseries_csv(path: Path, d: FlightData) -> int:
    """Write the file; returns the number of data rows."""
    rows = 0
    names = [f"robot{i + 1}" for i in range(d.n)]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for t in range(len(d.t_s)):
            ts = f"{d.t_s[t]:.3f}"
            P, V, R, Q = d.robot_pos_m[t], d.robot_vel_m_s[t], d.ref_m[t], d.node_m[t]
            for i in range(d.n):
                w.writerow([ts, names[i], *map(_f, P[i]), *map(_f, V[i]), *map(_f, R[i]), *map(_f, Q[i]),
                            _f(d.tension_n[t, i]), d.mode[t][i], int(d.attached[t, i])])
            w.writerow([ts, "payload", *map(_f, d.payload_pos_m[t]), *map(_f, d.payload_vel_m_s[t]),
                        *map(_f, d.payload_ref_m[t]), "", "", "",
                        _f(float((d.tension_n[t] * d.attached[t]).sum())), "", ""])
            rows += d.n + 1
    return rows
