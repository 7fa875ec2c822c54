"""telemetry.rrd (rerun): a 3-D scene (robots, virtual nodes, payload, cables coloured by
tension, wind, trajectories), time series (tension per robot, speeds, tracking error) and a
default blueprint. Everything is batched: one entity per kind of object, never one per robot,
so 500 robots cost the same number of log calls as 5.

Entities (timeline `sim_time`):
  scene/robots, scene/nodes, scene/payload (Points3D), scene/cables (LineStrips3D),
  scene/wind (Arrows3D), scene/platforms (Boxes3D, static), scene/trajectories/* (static, at the end)
  plots/tension (Scalars: one series per robot up to TENSION_SERIES_MAX robots; above, three
  series [min, mean, max] over the hooked robots, as 500 legend entries cannot be read: each
  robot's tension is then in its cable's colour and in timeseries.csv),
  plots/speed (Scalars [payload, robot 1]), plots/tracking_error (Scalars [m])
At 500 robots and 10 Hz: 10 entities, ~12 MB for swarm_500's 45 s, ~5 ms CPU per sample.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mission.schema import Mission

TIMELINE = "sim_time"
TENSION_SERIES_MAX = 16       # more robots: plots/tension is [min, mean, max] over the hooked robots


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="scene", origin="scene"),
            rrb.Vertical(
                rrb.TimeSeriesView(name="cable tension (N)", origin="plots/tension"),
                rrb.TimeSeriesView(name="speed (m/s)", origin="plots/speed"),
                rrb.TimeSeriesView(name="tracking error (m)", origin="plots/tracking_error"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _tension_colors(t_n: np.ndarray, scale_n: float) -> np.ndarray:
    """Blue (slack) -> red (twice the equal share), RGB uint8."""
    u = np.clip(t_n / max(scale_n, 1e-6), 0.0, 1.0)[:, None]
    lo, hi = np.array([40, 90, 255]), np.array([255, 40, 30])
    return (lo + (hi - lo) * u).astype(np.uint8)


class RrdLogger:
    """Streams samples to `path` (and to a live viewer when `live`)."""

    def __init__(self, mission: Mission, path: Path | None, *, live: bool = False):
        self.m = mission
        self.n = mission.robot_count
        # Big chunks: flush every 2 s of wall time or 4 MB, not every 8 ms (10x smaller files).
        batcher = rr.ChunkBatcherConfig(flush_tick=2.0, flush_num_bytes=4 << 20, flush_num_rows=100_000)
        self.rec = rr.RecordingStream(application_id="swarmlift", recording_id=f"{mission.name}-{mission.seed}",
                                      batcher_config=batcher)
        sinks = []
        if live:
            try:
                self.rec.spawn(connect=False, default_blueprint=blueprint())
                sinks.append(rr.GrpcSink())
            except Exception as err:    # no viewer binary / no display: keep the file only
                import sys
                print(f"--live: could not start the rerun viewer ({err}); recording to the file only",
                      file=sys.stderr)
        if path is not None:
            sinks.append(rr.FileSink(str(path)))
        self.rec.set_sinks(*sinks, default_blueprint=blueprint())
        self.share_n = mission.world_truth().payload.mass_kg * mission.world.gravity_m_s2 / self.n
        self._static()

    def _static(self) -> None:
        r = self.rec
        r.log("scene", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        ps = self.m.world.platforms
        if ps:
            r.log("scene/platforms", rr.Boxes3D(
                centers=[(p.center_xy_m[0], p.center_xy_m[1], 0.5 * p.size_m[2]) for p in ps],
                sizes=[p.size_m for p in ps], labels=[p.name for p in ps], colors=[(150, 150, 150)] * len(ps)),
                static=True)
        self.per_robot_tension = self.n <= TENSION_SERIES_MAX
        names = ([f"robot{k}" for k in range(1, self.n + 1)] if self.per_robot_tension
                 else ["min (hooked robots)", "mean (hooked robots)", "max (hooked robots)"])
        r.log("plots/tension", rr.SeriesLines(names=names), static=True)
        r.log("plots/speed", rr.SeriesLines(names=["payload", "robot1"]), static=True)
        r.log("plots/tracking_error", rr.SeriesLines(names=["tracking error"]), static=True)

    def log_sample(self, s: dict) -> None:
        """One recorder sample (see `FlightRecorder.record`)."""
        r = self.rec
        r.set_time(TIMELINE, duration=s["t_s"])
        pos, att, ten = s["robot_pos_m"], s["attached"], s["tension_n"]
        pay = s["payload_pos_m"]
        r.log("scene/robots", rr.Points3D(pos, radii=0.25, colors=np.where(att[:, None], [[220, 40, 40]], [[120, 120, 120]]).astype(np.uint8)))
        node = s["node_m"]
        ok = np.all(np.isfinite(node), axis=1)
        r.log("scene/nodes", rr.Points3D(node[ok], radii=0.12, colors=[(20, 30, 150)]))
        r.log("scene/payload", rr.Points3D([pay], radii=0.3, colors=[(40, 200, 60)]))
        idx = np.flatnonzero(att)
        strips = np.stack([pos[idx], np.repeat(pay[None], len(idx), axis=0)], axis=1)
        r.log("scene/cables", rr.LineStrips3D(strips, radii=0.02, colors=_tension_colors(ten[idx], 2 * self.share_n)))
        r.log("scene/wind", rr.Arrows3D(origins=[pay + (0, 0, 4.0)], vectors=[s["wind_m_s"]], colors=[(0, 180, 220)]))
        if self.per_robot_tension:
            r.log("plots/tension", rr.Scalars(ten))
        elif len(idx):
            th = ten[idx]
            r.log("plots/tension", rr.Scalars([float(th.min()), float(th.mean()), float(th.max())]))
        r.log("plots/speed", rr.Scalars([float(np.linalg.norm(s["payload_vel_m_s"])),
                                          float(np.linalg.norm(s["robot_vel_m_s"][0]))]))
        e = float(np.linalg.norm(pay - s["payload_ref_m"]))
        if np.isfinite(e):
            r.log("plots/tracking_error", rr.Scalars([e]))

    def close(self, data=None) -> None:
        """Log the trajectories (static) and write the file footer."""
        if data is not None and len(data.t_s) >= 2:
            self.rec.log("scene/trajectories/payload", rr.LineStrips3D([data.payload_pos_m], colors=[(40, 200, 60)],
                                                                      radii=0.03), static=True)
            step = max(1, self.n // 50)       # at most ~50 robot trails
            trails = np.swapaxes(data.robot_pos_m[:, ::step], 0, 1)
            self.rec.log("scene/trajectories/robots", rr.LineStrips3D(trails, radii=0.015, colors=[(220, 120, 120)]),
                         static=True)
        self.rec.flush()
        self.rec.disconnect()


def read_scalars(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """Read back a Scalars entity from an .rrd with rerun's reader: (t_s (T,), values (T, k))."""
    from rerun.chunk import RrdReader

    ts, vals = [], []
    for ch in RrdReader(str(path)).stream():
        if ch.entity_path != "/" + entity.strip("/") or TIMELINE not in ch.timeline_names:
            continue
        rb = ch.to_record_batch()
        col = rb.column("Scalars:scalars").to_pylist()
        t = rb.column(TIMELINE).cast("int64").to_pylist()
        ts.extend(x * 1e-9 for x in t)
        vals.extend(col)
    if not ts:
        return np.zeros(0), np.zeros((0, 0))
    order = np.argsort(ts, kind="stable")
    return np.asarray(ts)[order], np.asarray(vals, dtype=float)[order]


def entity_paths(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {ch.entity_path for ch in RrdReader(str(path)).stream()}
