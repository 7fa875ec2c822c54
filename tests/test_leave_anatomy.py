"""tools/leave_anatomy.py on a synthetic saved run (the report's own timeseries writer): the failed
robot's let-go, snatch and fall, a healthy robot letting go in the carry (a cascade), the
survivors' gap and the contacts after the failure by pair class and delay."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from tests import test_contact_anatomy as tca

_SPEC = importlib.util.spec_from_file_location("leave_anatomy",
                                               Path(__file__).resolve().parents[1] / "tools" / "leave_anatomy.py")
la = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(la)

T = tca.T


def _flight():
    d = tca._flight()                                   # robot 5 (all motors) fails at 18.0 s
    after = T >= 18.0
    d.robot_pos_m[after, 4, 2] -= 4.9 * (T[after] - 18.0) ** 2     # free fall
    d.tension_n[(T >= 18.0) & (T < 18.8), 4] = 0.0
    d.tension_n[(T >= 18.8) & (T < 19.0), 4] = 150.0               # snatch at the end of its cable
    d.attached[T >= 19.0, 4] = False                              # lets go 1.0 s after the failure
    d.attached[T >= 22.0, 1] = False                              # robot 2 lets go in the carry: a cascade
    d.attached[T >= 35.5, :] = False                              # the planned release
    return d


@pytest.fixture
def campaign(tmp_path) -> Path:
    return tca.write_saved_campaign(tmp_path, _flight(), {"events": tca.FAULTS})


def test_after_the_failure(campaign):
    flights, warn = la.load_campaign(campaign)
    assert warn == [] and len(flights) == 1
    run = campaign / "runs" / "fault__combined__dissipative__0"
    r = la.analyse(flights[0], la._attached(run, 5))
    assert r["robot"] == 5 and r["all_motors"] and r["t_s"] == pytest.approx(18.0)
    assert r["release_s"] == pytest.approx(1.0, abs=1e-6)
    assert r["tension_max_n"] == pytest.approx(150.0)
    assert r["taut_hooked_s"] == pytest.approx(0.2, abs=1e-6)       # the 150 N snatch, 18.8-19.0 s
    assert r["fall_5s_m"] == pytest.approx(4.9 * 25.0, abs=1e-3)
    assert r["others_let_go"] == [(2, pytest.approx(4.0, abs=1e-6))]
    # contacts after 18 s between healthy robots; robot 5's neighbours are 1 and 4:
    # 3-4 twice (one neighbour), 1-4 (the gap pair), 1-2 at 38 s (one neighbour); 5-ground is the failed robot's
    assert dict(r["contacts"]) == {"one neighbour": 3, "gap pair": 1}
    assert sorted(round(x, 3) for x in r["contact_dt_s"]) == [2.0, 2.5, 7.0, 20.0]
    g0 = r["geo"][0.0]
    assert float(np.sort(g0["az"])[0] + 360.0 - np.sort(g0["az"])[-1]) == pytest.approx(144.0, abs=0.01)   # positions written to 0.1 mm
    assert g0["radius"] == pytest.approx(np.full(4, 1.2), abs=1e-3)


def test_report(campaign, capsys):
    assert la.main([str(campaign), "--list"]) == 0
    out = capsys.readouterr().out
    assert "### dissipative, all failures: 1 flights" in out
    assert "pair: gap pair 1, one neighbour 3, neither 0" in out
    assert "(a cascade): in 1 of 1 flights, 1 robots" in out
    assert "| fault/combined/dissipative/0 | 5 | 18.0 | all | 1.00 |" in out
