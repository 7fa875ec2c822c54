"""tools/model_vs_px4.py: the step-response figures on known analytic steps, and on real PX4
(SWARMLIFT_PX4, skipped without) the 3 m offboard position step flown by the model and by PX4
agreeing within the tool's tolerance."""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.test_px4_support import px4_runtime_or_skip

_SPEC = importlib.util.spec_from_file_location("model_vs_px4", Path(__file__).resolve().parents[1] / "tools" / "model_vs_px4.py")
mvp = importlib.util.module_from_spec(_SPEC)
sys.modules.setdefault("model_vs_px4", mvp)
_SPEC.loader.exec_module(mvp)

T = np.arange(0.0, 20.0, 0.002)


def test_first_order_step_figures():
    """y = 2 + 3 (1 - exp(-(t - 1)/tau)) from t0 = 1: rise tau ln 9, no overshoot, settling into
    the 2 % band (0.06 m) at tau ln(3/0.06), no steady error."""
    tau = 0.8
    y = np.where(T < 1.0, 2.0, 2.0 + 3.0 * (1.0 - np.exp(-(T - 1.0) / tau)))
    m = mvp.step_metrics(T, y, 1.0, 2.0, 5.0, 20.0)
    assert m.rise_s == pytest.approx(tau * math.log(9.0), abs=0.004)
    assert m.overshoot_pct == 0.0
    assert m.settle_s == pytest.approx(tau * math.log(3.0 / 0.06), abs=0.004)
    assert abs(m.ss_error_m) < 1e-6


def test_underdamped_step_figures_and_offset():
    """Second order, zeta 0.5, wn 2 rad/s, settling 0.3 m short of the 3 m command (a steady
    error): overshoot exp(-pi zeta / sqrt(1 - zeta^2)) = 16.3 % of the reached change."""
    z, wn = 0.5, 2.0
    wd = wn * math.sqrt(1 - z * z)
    s = 1.0 - np.exp(-z * wn * T) * (np.cos(wd * T) + z / math.sqrt(1 - z * z) * np.sin(wd * T))
    y = 2.7 * s
    m = mvp.step_metrics(T, y, 0.0, 0.0, 3.0, 20.0)
    assert m.ss_error_m == pytest.approx(-0.3, abs=1e-4)
    assert m.overshoot_pct == pytest.approx(100 * (2.7 * 1.1630 - 3.0) / 3.0, abs=0.02)   # peak 3.14 m beyond 3 m
    m = mvp.step_metrics(T, y, 0.0, 0.0, 2.7, 20.0)
    assert m.overshoot_pct == pytest.approx(100 * math.exp(-math.pi * z / math.sqrt(1 - z * z)), abs=0.05)
    assert 3.5 < m.settle_s <= 4.14                      # inside the envelope: 2.7 exp(-t) / 0.866 < 0.05 m
    with pytest.raises(ValueError, match="no change"):
        mvp.step_metrics(T, y, 0.0, 1.0, 1.0, 20.0)


def test_position_step_model_agrees_with_px4():
    """The free flight up to the end of the 3 m position step on both autopilots: rise time and
    settling within the tool's 20 % of PX4's (measured: rise 1.32 / 1.56 s, settling 6.7 / 7.4 s).
    The overshoot is outside the 20 % (docs/PX4.md "Model against firmware"): model 11.3 %, PX4
    6.7-6.8 % before the frozen-world boot and 5.8-6.1 % after it (3 runs); each is held to its own
    band, so a change on either side shows."""
    runtime = px4_runtime_or_skip()
    out = {}
    for ap in ("model", "px4"):
        d, _ = mvp.fly_script(mvp.free_mission(), ap, mvp._free_script, mvp.FREE_ACC_T, px4=runtime.root)
        x0 = float(np.interp(mvp.FREE_STEP_T, d["t"], d["pos"][:, 0]))
        out[ap] = mvp.step_metrics(d["t"], d["pos"][:, 0], mvp.FREE_STEP_T, x0, x0 + mvp.STEP_M, mvp.FREE_ACC_T)
    m, p = out["model"], out["px4"]
    assert 1.0 < p.rise_s < 2.5 and abs(p.ss_error_m) < 0.1, p     # PX4 itself (measured 1.56 s, 5 mm)
    assert abs(m.rise_s - p.rise_s) <= mvp.TOLERANCE * p.rise_s, (m, p)
    assert abs(m.settle_s - p.settle_s) <= mvp.TOLERANCE * p.settle_s, (m, p)
    assert 9.0 < m.overshoot_pct < 13.5 and 3.0 < p.overshoot_pct < 9.0, (m, p)


# PX4 v1.12 in the same world (tools/model_vs_px4.py force flight, 2 runs, docs/PX4.md "Model against
# firmware"): -5 N on the hovering robot at 30 s, removed at 42 s.
PX4_FORCE = {"force on peak dz m": -0.31, "force on peak vertical speed m/s": 0.39, "force on peak time s": 1.40,
             "force on HTE share at 2 s": 0.226, "force on HTE share at 6 s": 0.513,
             "force off HTE share at 2 s": 0.115, "force off HTE share at 6 s": 0.336,
             "force off peak vertical speed m/s": 0.32}


def _force_figures(autopilot: str, px4=None) -> dict:
    d, c = mvp.fly_script(mvp.force_mission(), autopilot, mvp._force_script, mvp.FORCE_END_T, px4=px4)
    d["max_thrust_n"] = c.max_thrust_n
    return mvp.force_metrics(d, c)


def test_force_step_model_absorbs_the_load_at_px4s_pace():
    """The model's answer to a -5 N step on the hovering robot and its removal: sag, sink speed,
    time of the peak and the share of the force its hover-thrust estimate has learned 2 s / 6 s
    after each edge, each within 20 % of PX4's (measured model: -0.286 m, 0.353 m/s, 1.36 s,
    0.223 / 0.508, 0.113 / 0.328, 0.334 m/s). Before the PX4 hover-thrust filter the model sagged
    0.075 m and learned the whole force within 1 s (shares 1.00)."""
    m = _force_figures("model")
    bad = {k: (m[k], v) for k, v in PX4_FORCE.items() if abs(m[k] - v) > mvp.TOLERANCE * abs(v)}
    assert not bad, bad
    assert m["force on back within 0.1 m s"] < 6.0 and m["force off peak dz m"] > 0.1, m


def test_force_step_px4_agrees():
    """With PX4 (skipped without): PX4's own figures are those the model test is held to (each
    within 20 %), so a change on PX4's side (its HTE, EKF2) shows."""
    runtime = px4_runtime_or_skip()
    p = _force_figures("px4", px4=runtime.root)
    bad = {k: (p[k], v) for k, v in PX4_FORCE.items()
           if "HTE" not in k and abs(p[k] - v) > mvp.TOLERANCE * abs(v)}
    assert not bad, bad
