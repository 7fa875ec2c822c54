"""tools/contact_visibility.py: the body z axis of a quaternion, the field-of-view test per mount,
and the both / one / neither counts of its table (the re-flight itself is a campaign flight)."""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

_TOOLS = Path(__file__).resolve().parents[1] / "tools"
sys.path.insert(0, str(_TOOLS))
_SPEC = importlib.util.spec_from_file_location("contact_visibility", _TOOLS / "contact_visibility.py")
cv = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(cv)


def test_body_z_axis_matches_scipy():
    q = Rotation.from_euler("xyz", [[20, 0, 0], [0, -35, 10], [5, 15, 170]], degrees=True).as_quat()
    z = cv._quat_z_axis(q * 2.0)                    # not normalised: the function normalises
    assert np.allclose(z, Rotation.from_quat(q).apply([0.0, 0.0, 1.0]), atol=1e-12)


def test_in_view_body_and_levelled_mounts():
    """A neighbour 1.1 m away and 0.3 m lower (-15.3 deg): outside the MID360's -7 deg edge on
    either mount, inside +-22.5 deg; tilted 20 deg away from it the body sees it at -35.3 deg
    (only +-45 deg holds it), tilted 20 deg towards it at +4.7 deg."""
    rel = np.array([[1.1, 0.0, -0.3]])
    level_z = np.array([[0.0, 0.0, 1.0]])
    tilt_to = Rotation.from_euler("y", 20, degrees=True).apply([0.0, 0.0, 1.0])[None]    # body z leans to +x
    tilt_away = Rotation.from_euler("y", -20, degrees=True).apply([0.0, 0.0, 1.0])[None]
    el = math.degrees(math.asin(float(rel[0] @ tilt_away[0]) / float(np.linalg.norm(rel))))
    assert abs(el - (-35.3)) < 0.1
    assert not cv.in_view(rel, level_z, -7.0, 53.0, "body", 8.0)[0]
    assert not cv.in_view(rel, tilt_away, -7.0, 53.0, "level", 8.0)[0]    # levelled: the tilt does not matter
    assert cv.in_view(rel, level_z, -22.5, 22.5, "body", 8.0)[0]
    assert not cv.in_view(rel, tilt_away, -22.5, 22.5, "body", 8.0)[0]    # -35.3 deg in that body
    assert cv.in_view(rel, tilt_away, -45.0, 45.0, "body", 8.0)[0]
    assert cv.in_view(rel, tilt_to, -7.0, 53.0, "body", 8.0)[0]           # +4.7 deg: the MID360 sees it
    assert not cv.in_view(rel, level_z, -45.0, 45.0, "body", 1.0)[0]      # beyond the range


def _row(key, phase, tracked, views, dz=-0.3):
    r = dict(key=key, t_s=20.0, pair="1-2", phase=phase, tracked_ij=tracked[0], tracked_ji=tracked[1], dz_m=dz,
             horiz_m=1.1, tilt_i_deg=10.0, tilt_j_deg=20.0, elev_body_i_deg=-16.0, elev_body_j_deg=12.0)
    for name in cv.SENSORS:
        r[f"view_ij:{name}"], r[f"view_ji:{name}"] = views.get(name, (0.0, 0.0))
    return r


def test_summary_counts_both_one_neither():
    mid, os0 = "mid360 (mission)", "+-45 body (OS0)"
    rows = [_row("a", "carry", (0.2, 0.9), {mid: (0.0, 1.0), os0: (1.0, 1.0)}),
            _row("a", "carry", (0.6, 0.7), {mid: (0.6, 0.5), os0: (1.0, 1.0)}),
            _row("b", "lowering", (0.0, 0.0), {mid: (0.49, 0.0), os0: (0.5, 0.2)})]
    text = cv.summarise(rows)
    line = {ln.split("|")[1].strip(): [c.strip() for c in ln.split("|")[1:-1]] for ln in text.splitlines()
            if ln.startswith("| ") and not ln.startswith("| phase")}
    names = list(cv.SENSORS)
    col = {n: 4 + i for i, n in enumerate(names)}
    assert line["carry"][1:4] == ["2", "1", "1 / 1 / 0"]          # contacts, flights, tracked
    assert line["carry"][col[mid]] == "1 / 1 / 0" and line["carry"][col[os0]] == "2 / 0 / 0"
    assert line["lowering"][3] == "0 / 0 / 1"
    assert line["lowering"][col[mid]] == "0 / 0 / 1" and line["lowering"][col[os0]] == "0 / 1 / 0"
    assert line["all"][1:4] == ["3", "2", "1 / 1 / 1"]
    assert line["all"][-1] == "-16.0"                              # the upper robot (i, dz < 0) looks down
