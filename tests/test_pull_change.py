"""`controller.gains.pull_change_tau_s` (addition `pull_change_feedforward`): a change of the robot's
own vertical cable pull is fed forward and fades with the time constant; the steady pull is left to
the autopilot; off (0, the default) the law is unchanged."""
from __future__ import annotations

import numpy as np
import pytest

from flightstack.control.dissipative import DissipativeController
from flightstack.plan import build_plan
from mission.loader import MissionError, parse_mission
from tests.pointmass import make_mission
from tests.test_handover_ring import FAULTS_GAINS, _hanging, _robot1


def _unload(c, t_end_s: float, before_n: float = 14.0, after_n: float = 6.0):
    """Robot 1 hanging at rest on its design slot: 4 s at before_n, then the cable unloads to
    after_n (the end of the lift on PX4 seed 1: 12 -> 5-8 N); the terms of every 20 ms step."""
    obs, ref = _hanging(c, float(c.design.radius_m[0]), rise_m=0.0, tension_n=before_n)
    unit = obs.cable_force_n / np.linalg.norm(obs.cable_force_n)
    out = []
    for k in range(int(round(t_end_s / 0.02)) + 1):
        t = 12.0 + 0.02 * k
        obs.t_s = ref.t_s = t
        obs.cable_force_n = unit * (before_n if t < 16.0 else after_n)
        out.append((t, c.compute(obs, ref).terms))
    return out


def test_an_unloading_cable_is_fed_forward_down_and_the_feed_forward_fades():
    plain = _unload(_robot1(FAULTS_GAINS), 16.0)
    fed = _unload(_robot1({**FAULTS_GAINS, "pull_change_tau_s": 3.0}), 16.0)
    by_t = {round(t, 2): (a, b) for (t, a), (_, b) in zip(plain, fed)}
    a, b = by_t[15.98]                                   # steady pull: nothing fed forward
    assert abs(b["tension_ff"][2]) < 0.05 and a["tension_ff"][2] == 0.0
    drop_z = (14.0 - 6.0) * abs(_hanging(_robot1(FAULTS_GAINS), 1.2, 0.0)[0].cable_force_n[2]) / 12.0
    a, b = by_t[17.0]                                    # 1 s after the drop: most of it fed forward, down
    assert -drop_z < b["tension_ff"][2] < -0.6 * drop_z
    assert a["tension_ff"][2] == 0.0
    assert b["acceleration_m_s2"][2] < a["acceleration_m_s2"][2] - 0.5   # commands down against the surplus
    a, b = by_t[28.0]                                    # 12 s later (4 tau): faded to < 3 %
    assert abs(b["tension_ff"][2]) < 0.03 * drop_z
    # m_eff from the slow pull: right after the drop the fed robot still counts the learned pull
    assert by_t[16.5][1]["m_eff"] > by_t[16.5][0]["m_eff"] + 0.1


def test_off_by_default_and_the_switch_turns_it_off():
    plain = _unload(_robot1(FAULTS_GAINS), 6.0)[-1][1]
    zero = _unload(_robot1({**FAULTS_GAINS, "pull_change_tau_s": 0.0}), 6.0)[-1][1]
    m = make_mission(n=5, mass_kg=5.0, cable_m=2.02, ring_m=1.2,
                     controller={"gains": {**FAULTS_GAINS, "pull_change_tau_s": 3.0},
                                 "additions": {"pull_change_feedforward": False}})
    switched = _unload(DissipativeController(m, 1, build_plan(m, 1).design), 6.0)[-1][1]
    for t in (zero, switched):
        np.testing.assert_array_equal(t["acceleration_m_s2"], plain["acceleration_m_s2"])


def test_bad_time_constant_is_refused_in_one_line():
    d = make_mission(n=3).model_dump(by_alias=True, exclude_none=True)
    d["controller"]["gains"] = {"pull_change_tau_s": -1.0}
    with pytest.raises(MissionError, match="pull_change_tau_s") as e:
        parse_mission(d)
    assert "pull_change_tau_s" in str(e.value).splitlines()[0]


def test_rise_share_0_feeds_only_an_unloading_cable():
    gains = {**FAULTS_GAINS, "pull_change_tau_s": 3.0, "pull_rise_share": 0.0}
    loading = _unload(_robot1(gains), 6.0, before_n=6.0, after_n=14.0)      # the pull grows at 16 s
    plain = _unload(_robot1(FAULTS_GAINS), 6.0, before_n=6.0, after_n=14.0)
    both = _unload(_robot1({**FAULTS_GAINS, "pull_change_tau_s": 3.0}), 6.0, before_n=6.0, after_n=14.0)
    for (t, a), (_, b), (_, c) in zip(loading, plain, both):
        if t >= 16.2:
            assert a["tension_ff"][2] == 0.0 and c["tension_ff"][2] > 1.0   # symmetric: fed up
    unloading = _unload(_robot1(gains), 6.0)
    assert unloading[-1][1]["tension_ff"][2] < -1.0                           # unloading: still fed down
