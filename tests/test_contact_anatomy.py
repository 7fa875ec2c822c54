"""tools/contact_anatomy.py on a synthetic saved campaign (the report's own timeseries writer):
each contact's phase, roles, geometry, mover and the healthy / first flags, and the table."""
from __future__ import annotations

import csv
import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from swarmlift.report.csv_writer import write_timeseries_csv
from swarmlift.report.recorder import FlightData

_SPEC = importlib.util.spec_from_file_location("contact_anatomy",
                                               Path(__file__).resolve().parents[1] / "tools" / "contact_anatomy.py")
ca = importlib.util.module_from_spec(_SPEC)
sys.modules.setdefault("contact_anatomy", ca)
_SPEC.loader.exec_module(ca)

N, DT = 5, 0.1
T = np.round(np.arange(0.0, 40.0 + 1e-9, DT), 3)
RING = np.array([[1.2 * math.cos(2 * math.pi * i / N), 1.2 * math.sin(2 * math.pi * i / N), 0.0] for i in range(N)])
FAULTS = [{"type": "motor_failure", "robot": 5, "t_s": 18.0, "motor": None},
          {"type": "link_loss", "robot": 3, "t_s": 19.0, "duration_s": 2.0},
          {"type": "gnss_glitch", "robot": 2, "t_s": 30.0, "duration_s": 1.0},
          {"type": "perception_dropout", "robot": 1, "t_s": 30.0, "duration_s": 1.0}]
#            t_s, robot, other (0: the ground)
CONTACTS = [(5.0, 2, 3), (12.0, 1, 2), (19.5, 5, 0), (20.0, 3, 4), (20.5, 3, 4), (25.0, 1, 4), (38.0, 1, 2)]


def _payload_ref_z(t):
    """0.125 m until 9 s, up to 4.125 m by 15 s, held until 29 s, down by 35 s."""
    return 0.125 + 4.0 * np.clip((t - 9.0) / 6.0, 0, 1) - 4.0 * np.clip((t - 29.0) / 6.0, 0, 1)


def _flight() -> FlightData:
    n_t = len(T)
    zr = _payload_ref_z(T)
    pos = np.repeat(RING[None], n_t, axis=0)
    pos[:, :, 2] = zr[:, None] + 2.0
    vel = np.zeros((n_t, N, 3))
    k = int(round((12.0 - ca.LOOKBACK_S) / DT))   # just before the 12 s contact: robot 1 flies at robot 2
    u = (RING[1] - RING[0]) / np.linalg.norm(RING[1] - RING[0])
    pos[k, 0, :2] = RING[0, :2] + 0.2 * u[:2]
    vel[k, 0] = 1.0 * u
    k = int(round((20.0 - ca.LOOKBACK_S) / DT))   # robots 3 and 4 close at 0.4 m/s each
    u = (RING[3] - RING[2]) / np.linalg.norm(RING[3] - RING[2])
    vel[k, 2], vel[k, 3] = 0.4 * u, -0.4 * u
    pos[k, 3, 2] += 0.3
    ref = pos.copy()
    ref[:, :, :2] = RING[None, :, :2]
    tension = np.full((n_t, N), 10.0)
    tension[(T >= 19.5) & (T <= 20.5), 3] = 0.2     # robot 4's cable slack then
    mode = []
    for t in T:
        row = ["takeoff" if t < 10.8 else "transport" if t < 35.5 else "release" if t < 36.5 else "clear"] * N
        if 19.0 <= t < 21.5:
            row[2] = "link_lost"
        mode.append(row)
    nan3 = np.full((n_t, 3), np.nan)
    pay = np.zeros((n_t, 3))
    pay[:, 2] = zr
    return FlightData(t_s=T, robot_pos_m=pos, robot_vel_m_s=vel, robot_tilt_deg=np.zeros((n_t, N)),
                      ref_m=ref, node_m=np.full((n_t, N, 3), np.nan), tension_n=tension,
                      attached=np.ones((n_t, N), bool), mode=mode, payload_pos_m=pay, payload_vel_m_s=np.zeros((n_t, 3)),
                      payload_ref_m=np.c_[np.zeros((n_t, 2)), zr], wind_m_s=nan3, min_separation_m=np.full(n_t, 1.41),
                      neighbours_seen=np.full((n_t, N), 4.0), thrust_saturated=np.zeros((n_t, N)))


def write_saved_campaign(tmp_path: Path, flight: FlightData, mission: dict) -> Path:
    """One saved dissipative fault run (timeseries.csv, summary.json with CONTACTS, mission.json)
    and its runs.csv row under tmp_path, as `swarmlift campaign --save-runs` writes them."""
    run = tmp_path / "runs" / "fault__combined__dissipative__0"
    run.mkdir(parents=True)
    write_timeseries_csv(run / "timeseries.csv", flight)
    events = [{"t_s": t, "type": "collision", "robot": i, "contact": "robot-robot" if j else "robot-ground",
               **({"other": j} if j else {})} for t, i, j in CONTACTS]
    (run / "summary.json").write_text(json.dumps({"events": events, "collisions_healthy": 6, "success": False,
                                                  "delivered": True}))
    (run / "mission.json").write_text(json.dumps(mission))
    with open(tmp_path / "runs.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, ["key", "method", "collisions", "out_dir"])
        w.writeheader()
        w.writerow({"key": "fault/combined/dissipative/0", "method": "dissipative", "collisions": 7, "out_dir": str(run)})
    return tmp_path


@pytest.fixture
def campaign(tmp_path) -> Path:
    robots = [{"cable_length_m": 2.02, "truth": {"cable_length_m": 1.4} if k == 3 else None} for k in range(1, N + 1)]
    return write_saved_campaign(tmp_path, _flight(), {"events": FAULTS, "robots": {"list": robots}})


def test_phases_roles_geometry_and_mover(campaign):
    flights, warn = ca.load_campaign(campaign)
    assert warn == [] and len(flights) == 1
    pt = ca.phase_times(flights[0])
    assert pt.lift_start_s == pytest.approx(9.1) and pt.lift_end_s == pytest.approx(15.0)
    assert pt.lower_start_s == pytest.approx(29.1)
    cs = {c.t_s: c for c in ca.classify(flights[0])}
    assert [cs[t].phase for t, _, _ in CONTACTS] == ["takeoff", "liftoff", "carry", "carry", "carry", "carry", "after_release"]
    assert [cs[t].healthy for t, _, _ in CONTACTS] == [True, True, False, True, True, True, True]
    assert [cs[t].first for t, _, _ in CONTACTS] == [True, False, False, False, False, False, False]
    assert [cs[t].new_episode for t, _, _ in CONTACTS] == [True, True, True, True, False, True, True]   # 3-4 again in 0.5 s
    assert [cs[t].after_failure for t, _, _ in CONTACTS] == [False, False, True, True, True, True, True]
    assert [cs[t].adjacent for t, _, _ in CONTACTS] == [True, True, False, True, True, False, True]
    assert [cs[t].gap_pair for t, _, _ in CONTACTS] == [False] * 5 + [True, False]   # 5's neighbours: 1 and 4

    c = cs[12.0]                                  # robot 1 at 1 m/s into robot 2, 0.2 m in from its slot
    assert c.roles == ("plain",) and c.mover == "i" and c.mover_role == "plain"
    assert c.closing_m_s == pytest.approx(1.0, abs=1e-3)
    assert c.horiz_m == pytest.approx(np.linalg.norm(RING[1] - RING[0]) - 0.2, abs=1e-3)
    assert c.vert_m == pytest.approx(0.0, abs=1e-3)
    assert c.off_ref_i_m == pytest.approx(0.2, abs=1e-3) and c.off_ref_j_m == pytest.approx(0.0, abs=1e-3)
    u = (RING[1] - RING[0]) / np.linalg.norm(RING[1] - RING[0])
    assert not c.shortest_cable and c.inner_radius_m == pytest.approx(np.linalg.norm(RING[0, :2] + 0.2 * u[:2]), abs=1e-3)
    assert cs[20.0].shortest_cable and flights[0].cable_scale[2] == pytest.approx(1.4 / 2.02)

    c = cs[20.0]                                  # link-lost robot 3 (holding) and robot 4, next to failed 5
    assert c.roles == ("link-lost-holding", "nbr-of-failed") and c.mover == "both"
    h = np.linalg.norm(RING[3] - RING[2])         # 0.8 m/s horizontally, 0.3 m apart vertically
    assert c.closing_m_s == pytest.approx(0.8 * h / math.hypot(h, 0.3), abs=1e-3) and c.vert_m == pytest.approx(0.3, abs=1e-3)
    assert c.tension_j_n == pytest.approx(0.2) and c.tension_i_n == pytest.approx(10.0)

    assert cs[38.0].mover == "drift" and cs[38.0].closing_m_s == pytest.approx(0.0)
    assert cs[19.5].kind == "robot-ground" and cs[19.5].j == 0 and cs[19.5].mover == "-"


def test_report_table_counts(campaign, capsys):
    assert ca.main([str(campaign)]) == 0
    out = capsys.readouterr().out
    assert "### dissipative: 1 flights, 6 contacts counted (6 healthy in summaries)" in out
    rows = {ln.split("|")[1].strip(): ln.split("|")[2:-1] for ln in out.splitlines()
            if ln.startswith("| ") and ln.split("|")[1].strip() in ca.PHASES}
    assert sorted(rows) == ["after_release", "carry", "liftoff", "takeoff"]
    # contacts, episodes, robot-robot, flights, first contacts, after the motor failure
    assert [rows["carry"][i].strip() for i in range(6)] == ["3", "2", "3", "1", "0", "3"]
    assert rows["carry"][6].strip() == "1 / 1"                 # 1-4: across the ring, 5's gap pair
    assert rows["carry"][7].strip() == "2"                     # robot 3 has the shortest cable: 3-4 twice
    assert rows["carry"][8].strip() == "link-lost-holding 2, nbr-of-failed 3"
    assert rows["carry"][12].strip() == "2 / 3"                # robot 4's slack cable (both onsets see it)
    assert rows["carry"][14].strip() == "1.20"                 # every robot on its 1.2 m slot
    assert rows["liftoff"][15].strip() == "1 / 0 / 0"
    assert "contacts per flight: median 6.0, total 6" in out
    assert "strict success 0/1 (Wilson 95 % 0.0-79.3 %), delivered 1/1, healthy contacts per flight median 6.0" in out
    assert ca.main([str(campaign), "--all"]) == 0
    assert "7 contacts counted" in capsys.readouterr().out


def test_not_a_campaign(tmp_path, capsys):
    assert ca.main([str(tmp_path)]) == 2
    assert "no runs.csv" in capsys.readouterr().err
