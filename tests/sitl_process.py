"""Shared by the real-time `swarmlift sitl` tests: start the command as a process, wait for it.

`running_sitl(mission_path, base_port, speed)` starts `swarmlift sitl`, collects its output and
yields (process, output lines) once it printed "ready"; a start that fails is a test failure with
the command's output. `wait_for(pred, timeout_s)` polls a predicate on the wall clock (these are
real-time tests) and returns its first truthy value, or None.
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HOME = (47.397742, 8.545594, 488.0)


def wait_for(pred, timeout_s: float, period_s: float = 0.05):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(period_s)
    return None


def free_vehicle_mission(name: str, seed: int, payload_start_m) -> str:
    """One free (unhooked) vehicle at the origin, a light payload out of its way, still air, the
    lowest rates the schema allows (halves the CPU per simulated second)."""
    x, y, z = payload_start_m
    return f"""
name: {name}
seed: {seed}
physics_rate_hz: 250
autopilot_rate_hz: 125
home: {{lat_deg: {HOME[0]}, lon_deg: {HOME[1]}, alt_m: {HOME[2]}}}
world: {{wind: {{speed_m_s: 0.0, turbulence: none}}}}
payload: {{mass_kg: 0.5, size_m: [0.2, 0.2, 0.1], start_m: [{x}, {y}, {z}]}}
robots:
  list:
    - {{start_m: [0.0, 0.0, 0.0], attached: false}}
"""


@contextlib.contextmanager
def running_sitl(mission_path: Path, base_port: int, speed: float, start_timeout_s: float = 120.0):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "swarmlift.cli", "sitl", str(mission_path), "--base-port",
                             str(base_port), "--speed", str(speed), "--status-every", "0"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(x.rstrip()) for x in proc.stdout], daemon=True).start()
    try:
        ok = wait_for(lambda: "ready" in lines or proc.poll() is not None, start_timeout_s)
        if proc.poll() is not None or not ok:
            pytest.fail("swarmlift sitl did not start:\n" + "\n".join(lines))
        yield proc, lines
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
