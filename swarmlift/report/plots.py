"""PNG figures in the style of the paper's Fig. 2-4 (matplotlib Agg, no display needed):
trajectories_top.png, trajectories_side.png, tension.png, tension_violin.png, speed.png."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swarmlift.report.recorder import FlightData  # noqa: E402

MAX_ROBOT_LINES = 20


def _robots_shown(n: int) -> np.ndarray:
    return np.arange(n) if n <= MAX_ROBOT_LINES else np.linspace(0, n - 1, MAX_ROBOT_LINES).astype(int)


def _trajectories(d: FlightData, ax, a: int, b: int, labels: tuple[str, str]) -> None:
    show = _robots_shown(d.n)
    for j, i in enumerate(show):
        ax.plot(d.robot_pos_m[:, i, a], d.robot_pos_m[:, i, b], color="tab:red", lw=0.8, alpha=0.7,
                label="robots" if j == 0 else None)
        nd = d.node_m[:, i]
        ax.plot(nd[:, a], nd[:, b], color="navy", lw=0.6, ls=":", alpha=0.7, label="virtual nodes" if j == 0 else None)
    sc = ax.scatter(d.payload_pos_m[:, a], d.payload_pos_m[:, b], c=np.linalg.norm(d.payload_vel_m_s, axis=1),
                    s=4, cmap="viridis", label="payload")
    ref = d.payload_ref_m
    ax.plot(ref[:, a], ref[:, b], color="k", lw=0.8, ls="--", label="payload reference")
    ax.set_xlabel(labels[0]); ax.set_ylabel(labels[1])
    ax.set_aspect("equal", adjustable="datalim"); ax.grid(alpha=0.3); ax.legend(fontsize=7, loc="best")
    plt.colorbar(sc, ax=ax, label="payload speed (m/s)")


MARKED_EVENTS = ("release", "motor_failure", "link_loss", "link_degrade", "perception_dropout", "join",
                 "gripper_forced")


def _mark_events(ax, events) -> None:
    """Black dashed lines at the mission events (as the paper marks its key moments)."""
    for e in events or []:
        if e.get("type") in MARKED_EVENTS:
            ax.axvline(e["t_s"], color="k", ls="--", lw=0.8)
            ax.text(e["t_s"], ax.get_ylim()[1], f" {e['type']} {e.get('robot', '')}", fontsize=7,
                    va="top", rotation=90)


def _platforms(ax, platforms, a: int, b: int) -> None:
    """Grey boxes for the mission's platforms (top view: footprint; side view: x-z outline)."""
    from matplotlib.patches import Rectangle
    for p in platforms or []:
        lo = (p.center_xy_m[0] - p.size_m[0] / 2, p.center_xy_m[1] - p.size_m[1] / 2, 0.0)
        ax.add_patch(Rectangle((lo[a], lo[b]), p.size_m[a], p.size_m[b], color="0.8", zorder=0))


def write_plots(out_dir: Path, d: FlightData, title: str = "", events: list | None = None,
                platforms: list | None = None) -> list[Path]:
    out_dir = Path(out_dir)
    files = []
    if len(d.t_s) < 2:
        return files

    def save(fig, name):
        p = out_dir / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(p)

    fig, ax = plt.subplots(figsize=(8, 6))
    _platforms(ax, platforms, 0, 1)
    _trajectories(d, ax, 0, 1, ("x east (m)", "y north (m)"))
    ax.set_title(f"{title} - top view")
    save(fig, "trajectories_top.png")

    fig, ax = plt.subplots(figsize=(8, 5))
    _platforms(ax, platforms, 0, 2)
    _trajectories(d, ax, 0, 2, ("x east (m)", "z up (m)"))
    ax.set_title(f"{title} - side view")
    save(fig, "trajectories_side.png")

    show = _robots_shown(d.n)
    fig, ax = plt.subplots(figsize=(9, 4))
    for i in show:
        ax.plot(d.t_s, d.tension_n[:, i], lw=0.8, label=f"robot {i + 1}")
    ax.set_xlabel("time (s)"); ax.set_ylabel("cable tension (N)"); ax.grid(alpha=0.3)
    if len(show) <= 10:
        ax.legend(fontsize=7, ncol=min(5, len(show)))
    _mark_events(ax, events)
    ax.set_title(f"{title} - cable tension")
    save(fig, "tension.png")

    fig, ax = plt.subplots(figsize=(max(5, 0.6 * len(show) + 2), 4))
    data = []
    for i in show:
        x = d.tension_n[d.attached[:, i] & (d.tension_n[:, i] > 0.0), i]
        data.append(x if len(x) else np.zeros(1))
    ax.violinplot(data, positions=np.arange(1, len(show) + 1), showmedians=True)
    ax.set_xticks(np.arange(1, len(show) + 1), [str(i + 1) for i in show])
    ax.set_xlabel("robot"); ax.set_ylabel("cable tension (N)"); ax.grid(alpha=0.3, axis="y")
    ax.set_title(f"{title} - tension distribution")
    save(fig, "tension_violin.png")

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(d.t_s, np.linalg.norm(d.payload_vel_m_s, axis=1), label="payload", color="tab:green")
    ax.plot(d.t_s, np.linalg.norm(d.robot_vel_m_s[:, 0], axis=1), label="robot 1", color="tab:red", lw=0.8)
    ax.set_xlabel("time (s)"); ax.set_ylabel("speed (m/s)"); ax.grid(alpha=0.3); ax.legend(fontsize=8)
    _mark_events(ax, events)
    ax.set_title(f"{title} - speed")
    save(fig, "speed.png")
    return files
