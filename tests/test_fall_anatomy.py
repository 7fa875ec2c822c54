"""tools/fall_anatomy.py on a hand-made saved run: the healthy let-go is found with the snatch and
climb before it, its order against the motor failure, and the failed robot's release delay."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tools import fall_anatomy as fa

COLS = ["t_s", "entity", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "tension_n", "mode", "attached"]


def _run(tmp_path: Path) -> Path:
    run = tmp_path / "runs" / "fault__combined__dissipative__0"
    run.mkdir(parents=True)
    with open(run / "timeseries.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, COLS)
        w.writeheader()
        for n in range(0, 300):                     # 0-29.9 s at 10 Hz
            t = n / 10
            w.writerow({"t_s": f"{t:.3f}", "entity": "payload", "z_m": 4.0, "vz_m_s": 0.0, "tension_n": ""})
            for k in (1, 2):
                climb = k == 2 and 24.0 <= t < 24.5   # robot 2 climbs at 2.5 m/s, then its cable jerks
                w.writerow({"t_s": f"{t:.3f}", "entity": f"robot{k}", "z_m": 7.0, "vz_m_s": 2.5 if climb else 0.0,
                            "tension_n": 300.0 if abs(t - 24.5) < 1e-6 else 12.0})
    events = [{"t_s": 20.9, "type": "stack", "robot": 1, "text": "own vehicle falling at 5.0 m/s: releasing the cable"},
              {"t_s": 21.2, "type": "gripper_open", "robot": 1, "by": "MAVLink"},
              {"t_s": 25.0, "type": "stack", "robot": 2, "text": "own vehicle falling at 4.0 m/s: releasing the cable"},
              {"t_s": 25.3, "type": "gripper_open", "robot": 2, "by": "MAVLink"}]
    (run / "summary.json").write_text(json.dumps({"events": events}))
    (run / "mission.json").write_text(json.dumps({"events": [{"type": "motor_failure", "robot": 1, "t_s": 20.0},
                                                             {"type": "link_loss", "robot": 2, "t_s": 15.0, "duration_s": 2.0}]}))
    return run


def test_a_healthy_let_go_after_a_snatch(tmp_path):
    f = fa.flight(_run(tmp_path))
    assert f["failed_release_s"] == {1: pytest.approx(1.2)}         # robot 1 failed at 20.0, gripper open 21.2
    (h,) = f["healthy"]                                               # robot 1's let-go is the failure's, not counted
    assert h["robot"] == 2 and h["t_s"] == 25.0
    assert h["max_tension_n"] == 300.0 and h["max_climb_m_s"] == 2.5
    assert h["hook_over_payload_m"] == pytest.approx(3.0)
    assert h["after_failure_s"] == pytest.approx(5.0) and h["after_previous_s"] == pytest.approx(4.1)
    assert h["own_link_lost_before"]
