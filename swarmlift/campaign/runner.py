"""Run a campaign's flights: serially, on local processes (spawn) or on a Dask cluster.

Resumable by construction: every finished flight is appended to `runs.csv` at once (flushed and
fsync'ed), and a rerun skips every run key already in the file. A run whose function raises is
recorded as failed with its error; a worker process that dies is retried once, then recorded as
failed. KeyboardInterrupt stops the campaign, keeping every finished row.

The run function is injectable (`run_fn(spec) -> dict of metrics`): the default flies the
mission with `swarmlift.fly.fly`; tests pass cheap stand-ins. It must be a module-level
function so that spawned processes and Dask workers can import it.
"""
from __future__ import annotations

import contextlib
import csv
import importlib
import io
import os
import shutil
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from pathlib import Path
from typing import Callable, Iterable, Optional

from swarmlift.campaign.faults import COLUMNS as FAULT_COLUMNS
from swarmlift.campaign.faults import fault_columns, first_failure
from swarmlift.campaign.grid import RunSpec, build_mission

COLUMNS = ["key", "grid", "method", "factor", "level", "repeat", "seed",
           "tracking_error_carry_median_m", "tracking_error_carry_p95_m", "tracking_error_carry_max_m",
           "thrust_saturated_fraction", "neighbours_seen_mean",
           "success", "delivered", "collisions", "robots_down", "sim_s", "wall_s", "cpu_s",
           "failed_criteria"] + FAULT_COLUMNS + ["error", "out_dir"]

RunFn = Callable[[RunSpec], dict]


def fly_run(spec: RunSpec) -> dict:
    """The default run function: build the mission and fly it in lockstep."""
    from swarmlift.fly import fly  # imported in the worker: one PyBullet client per process
    mission = build_mission(spec)
    out = Path(spec.out_dir) if spec.out_dir else None
    if out is not None and out.is_dir():
        shutil.rmtree(out)        # a run without a row in runs.csv: its folder is from an interrupted try
    summary = fly(mission, out_dir=out, seed=spec.seed, progress=False, duration_s=spec.duration_s)
    if summary.get("interrupted"):
        if out is not None:
            shutil.rmtree(out, ignore_errors=True)   # not a result: no folder for it either
        raise KeyboardInterrupt   # Ctrl-C ended the flight early: not a result, fly it again on resume
    te = summary.get("tracking_error_carry_m") or {}
    return {"tracking_error_carry_median_m": te.get("median"), "tracking_error_carry_p95_m": te.get("p95"),
            "tracking_error_carry_max_m": te.get("max"),
            "thrust_saturated_fraction": summary.get("thrust_saturated_fraction"),
            "neighbours_seen_mean": summary.get("neighbours_seen_mean"),
            "success": bool(summary.get("success", False)),
            "delivered": summary.get("delivered"), "collisions": summary.get("collisions"),
            "robots_down": len(summary.get("robots_down") or []),
            "sim_s": summary.get("sim_time_s"), "error": summary.get("error") or "",
            "failed_criteria": "; ".join(summary.get("failed_criteria") or [])[:300],
            "first_failure": first_failure(summary)}


def resolve_run_fn(name: str | None) -> RunFn:
    """'module:function' -> the function (default: fly_run)."""
    if not name:
        return fly_run
    mod, _, fn = name.partition(":")
    if not mod or not fn or not all(p.isidentifier() for p in mod.split(".")) or not fn.isidentifier():
        raise ValueError(f"--run-fn: must be 'module:function', got {name!r}")
    try:
        f = getattr(importlib.import_module(mod), fn)
    except ImportError as err:
        raise ValueError(f"--run-fn {name!r}: cannot import {mod} ({err})") from None
    except AttributeError:
        raise ValueError(f"--run-fn {name!r}: {mod} has no {fn}") from None
    if not callable(f):
        raise ValueError(f"--run-fn {name!r}: not a function")
    return f


def execute(run_fn: RunFn, spec: RunSpec) -> dict:
    """Run one flight and return its CSV row; an exception becomes a failed row with the error."""
    t0, c0 = time.perf_counter(), time.process_time()
    row = {"key": spec.key, "grid": spec.grid, "method": spec.method, "factor": spec.factor,
           "level": spec.level, "repeat": spec.repeat, "seed": spec.seed, "out_dir": spec.out_dir or ""}
    with contextlib.suppress(ValueError):      # an invalid mission: the flight below records its error
        row.update(fault_columns(build_mission(spec)))
    try:
        metrics = run_fn(spec) or {}
        row.update({k: v for k, v in metrics.items() if k in COLUMNS})
        row["error"] = str(metrics.get("error") or "")
    except Exception as err:  # noqa: BLE001 - any crash of one flight is data, not a campaign stop
        tb = traceback.format_exception_only(type(err), err)[-1].strip()
        row.update({"success": False, "error": tb[:500], "first_failure": "error"})
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    row["cpu_s"] = round(time.process_time() - c0, 3)   # this process's CPU: the cost on a shared machine
    return row


# ------------------------------------------------------------------------------ runs.csv

def read_rows(path: str | Path) -> list[dict]:
    """Rows of runs.csv; a torn last line (campaign killed mid-write) is dropped."""
    p = Path(path)
    if not p.is_file():
        return []
    text = p.read_text()
    if not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]   # the last line was cut in the middle of a write
    rows = []
    for r in csv.DictReader(io.StringIO(text)):
        if r.get("key") and None not in r and None not in r.values():
            rows.append(r)
    return rows


class CsvSink:
    """Append-only runs.csv; each row is written, flushed and fsync'ed as soon as it exists."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fresh = not self.path.is_file() or self.path.stat().st_size == 0
        self.columns = list(COLUMNS)
        if not fresh:
            with open(self.path, "rb+") as f:  # repair a torn last line so appends start clean
                data = f.read()
                if not data.endswith(b"\n"):
                    cut = data.rfind(b"\n") + 1
                    f.truncate(cut)
            # resuming a file written by an older version: keep its columns, so rows line up
            header = next(csv.reader(io.StringIO(data.decode(errors="replace").split("\n", 1)[0])), [])
            if "key" in header:
                self.columns = header
        self._f = open(self.path, "a", newline="")
        self._w = csv.DictWriter(self._f, fieldnames=self.columns, extrasaction="ignore")
        if fresh:
            self._w.writeheader()
            self._flush()

    def _flush(self):
        self._f.flush()
        os.fsync(self._f.fileno())

    def write(self, row: dict) -> None:
        self._w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in self.columns})
        self._flush()

    def close(self):
        self._f.close()


def done_keys(rows: Iterable[dict], retry_failed: bool = False) -> set[str]:
    keys = set()
    for r in rows:
        if retry_failed and r.get("error"):
            continue
        keys.add(r["key"])
    return keys


# ------------------------------------------------------------------------------ executors

def _progress(total: int, initial: int, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, disable=not enabled, unit="flight", smoothing=0.1)


def run_campaign(specs: list[RunSpec], csv_path: str | Path, *, run_fn: RunFn | None = None,
                 workers: int = 2, dask_address: Optional[str] = None, progress: bool = True,
                 retry_failed: bool = False) -> dict:
    """Fly every spec whose key is not yet in `csv_path`. Returns counts {total, skipped, ran, failed}.

    workers == 0 runs in this process (no pickling; used by tests and debugging)."""
    run_fn = run_fn or fly_run
    keys = done_keys(read_rows(csv_path), retry_failed)
    todo = [s for s in specs if s.key not in keys]
    stats = {"total": len(specs), "skipped": len(specs) - len(todo), "ran": 0, "failed": 0}
    sink = CsvSink(csv_path)
    bar = _progress(len(specs), stats["skipped"], progress)

    def record(row: dict):
        sink.write(row)
        stats["ran"] += 1
        stats["failed"] += bool(row.get("error"))
        bar.update(1)

    try:
        if not todo:
            pass
        elif dask_address:
            _run_dask(todo, run_fn, dask_address, record)
        elif workers <= 0:
            for spec in todo:
                record(execute(run_fn, spec))
        else:
            _run_processes(todo, run_fn, workers, record)
    finally:
        bar.close()
        sink.close()
    return stats


def _run_processes(todo: list[RunSpec], run_fn: RunFn, workers: int, record) -> None:
    """A spawn process pool with at most 2 flights in flight per worker. A worker that dies
    breaks the pool: the flights that were in flight are then flown again one at a time in a
    fresh single-worker pool, so the one that kills its process is recorded as failed and the
    innocent ones are kept."""
    pending = list(reversed(todo))
    ctx = get_context("spawn")
    while pending:
        suspects: list[RunSpec] = []
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
        inflight: dict = {}
        broken = False
        try:
            while (pending or inflight) and not broken:
                while pending and len(inflight) < 2 * workers:
                    spec = pending.pop()
                    try:
                        fut = pool.submit(execute, run_fn, spec)
                    except BrokenProcessPool:      # broke since the last completion
                        pending.append(spec)
                        broken = True
                        break
                    inflight[fut] = spec
                if not inflight:
                    break
                done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                for fut in done:
                    spec = inflight.pop(fut)
                    try:
                        record(fut.result())
                    except BrokenProcessPool:
                        suspects.append(spec)
                        broken = True
            suspects.extend(inflight.values())
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=not suspects, cancel_futures=True)
        for spec in suspects:
            _run_alone(spec, run_fn, ctx, record)


def _run_alone(spec: RunSpec, run_fn: RunFn, ctx, record) -> None:
    with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
        try:
            record(pool.submit(execute, run_fn, spec).result())
        except BrokenProcessPool:
            record({"key": spec.key, "grid": spec.grid, "method": spec.method, "factor": spec.factor,
                    "level": spec.level, "repeat": spec.repeat, "seed": spec.seed, "success": False,
                    "error": "worker process died while flying this run", "out_dir": spec.out_dir or ""})


def _run_dask(todo: list[RunSpec], run_fn: RunFn, address: str, record) -> None:
    """Same flights on an existing Dask cluster; rows are written here, as results arrive."""
    from distributed import Client, as_completed
    with Client(address) as client:
        futures = client.map(execute, [run_fn] * len(todo), todo, pure=False,
                             key=[f"swarmlift-{s.grid}-{s.key}-{os.getpid()}-{time.time_ns()}" for s in todo])
        by_key = {f.key: s for f, s in zip(futures, todo)}
        try:
            for fut in as_completed(futures):
                spec = by_key[fut.key]
                try:
                    record(fut.result())
                except Exception as err:  # a worker lost twice, or a serialisation failure
                    record({"key": spec.key, "grid": spec.grid, "method": spec.method, "factor": spec.factor,
                            "level": spec.level, "repeat": spec.repeat, "seed": spec.seed, "success": False,
                            "error": f"dask: {type(err).__name__}: {err}"[:500], "out_dir": spec.out_dir or ""})
        except KeyboardInterrupt:
            client.cancel(futures)
            raise
