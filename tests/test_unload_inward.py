"""`controller.gains.unload_inward_ratio` (addition `unload_inward_gate`): while the robot's own
vertical cable pull is below the ratio x the slow pull its autopilot has learned, the node-robot
spring's and damper's horizontal push towards the payload axis fades out; the vertical part and
everything else of the law are unchanged; off (0, the default) the law is unchanged."""
from __future__ import annotations

import numpy as np
import pytest

from flightstack.control.dissipative import DissipativeController
from flightstack.plan import build_plan
from mission.loader import MissionError, parse_mission
from tests.pointmass import make_mission
from tests.test_handover_ring import FAULTS_GAINS, _hanging, _robot1


def _unload(c, t_end_s: float, before_n: float = 14.0, after_n: float = 6.0, climb_m: float = 0.6):
    """Robot 1 hanging at rest on its design slot, 4 s at before_n, then the cable unloads to
    after_n (the end of the lift on PX4 seed 1: 12 -> 5-8 N) and the robot is climb_m higher
    (its thrust surplus; the node-robot spring compressed: it pulls the robot down and in);
    the terms of every 20 ms step."""
    obs, ref = _hanging(c, float(c.design.radius_m[0]), rise_m=0.0, tension_n=before_n)
    start = obs.position_m.copy()
    unit = obs.cable_force_n / np.linalg.norm(obs.cable_force_n)
    radial = obs.position_m[:2] - obs.payload_position_m[:2]
    radial = radial / np.linalg.norm(radial)
    out = []
    for k in range(int(round(t_end_s / 0.02)) + 1):
        t = 12.0 + 0.02 * k
        obs.t_s = ref.t_s = t
        obs.cable_force_n = unit * (before_n if t < 16.0 else after_n)
        obs.position_m = start + [0.0, 0.0, 0.0 if t < 16.0 else climb_m]
        out.append((round(t, 2), c.compute(obs, ref).terms))
    return out, radial


def _inward_n(terms, radial) -> float:
    """Horizontal node-robot spring + damper push along the outward radial direction (N, < 0: in)."""
    return float((terms["spring_robot"][:2] + terms["damping_robot"][:2]) @ radial)


def test_an_unloaded_cable_drops_the_inward_push_and_keeps_the_downward_one():
    plain, radial = _unload(_robot1(FAULTS_GAINS), 8.0)
    gated, _ = _unload(_robot1({**FAULTS_GAINS, "unload_inward_ratio": 0.8}), 8.0)
    p, g = dict(plain), dict(gated)
    # steady pull: the gate is shut, the same law to the bit
    np.testing.assert_array_equal(g[15.98]["acceleration_m_s2"], p[15.98]["acceleration_m_s2"])
    # 1 s after 14 -> 6 N and the climb (the pull ~0.5 of the learned one, below 0.8 - 0.25): plain,
    # the spring pulls the robot down and in; gated, down only
    assert _inward_n(p[16.5], radial) < -4.0 and _inward_n(g[16.5], radial) > _inward_n(p[16.5], radial) + 3.0
    assert _inward_n(p[17.0], radial) < -3.0 and abs(_inward_n(g[17.0], radial)) < 1e-9
    for t in (16.5, 17.0):
        assert g[t]["spring_robot"][2] == p[t]["spring_robot"][2] < -5.0               # still pulled down
        assert g[t]["acceleration_m_s2"][:2] @ radial > p[t]["acceleration_m_s2"][:2] @ radial + 1.0
    # the learned pull follows (3 s low-pass): 4 s after the drop the gate is still partly shut,
    # 7 s after it open again (pull over learned pull above the ratio)
    for t_end_s, shut in ((8.0, True), (11.0, False)):
        c = _robot1({**FAULTS_GAINS, "unload_inward_ratio": 0.8})
        _unload(c, t_end_s)
        st = c.state[0]
        assert (st["force_filt_n"][2] / st["pull_slow_n"] < 0.8) == shut, (t_end_s, st["force_filt_n"][2] / st["pull_slow_n"])


def test_a_growing_pull_leaves_the_law_unchanged():
    plain, _ = _unload(_robot1(FAULTS_GAINS), 6.0, before_n=6.0, after_n=14.0)
    gated, _ = _unload(_robot1({**FAULTS_GAINS, "unload_inward_ratio": 0.8}), 6.0, before_n=6.0, after_n=14.0)
    for (_, a), (_, b) in zip(plain, gated):
        np.testing.assert_array_equal(a["acceleration_m_s2"], b["acceleration_m_s2"])


def test_off_by_default_and_the_switch_turns_it_off():
    plain = _unload(_robot1(FAULTS_GAINS), 4.0)[0][-1][1]
    zero = _unload(_robot1({**FAULTS_GAINS, "unload_inward_ratio": 0.0}), 4.0)[0][-1][1]
    m = make_mission(n=5, mass_kg=5.0, cable_m=2.02, ring_m=1.2,
                     controller={"gains": {**FAULTS_GAINS, "unload_inward_ratio": 0.8},
                                 "additions": {"unload_inward_gate": False}})
    switched = _unload(DissipativeController(m, 1, build_plan(m, 1).design), 4.0)[0][-1][1]
    for t in (zero, switched):
        np.testing.assert_array_equal(t["acceleration_m_s2"], plain["acceleration_m_s2"])


def test_bad_ratio_is_refused_in_one_line():
    d = make_mission(n=3).model_dump(by_alias=True, exclude_none=True)
    d["controller"]["gains"] = {"unload_inward_ratio": 1.5}
    with pytest.raises(MissionError, match="unload_inward_ratio") as e:
        parse_mission(d)
    assert "unload_inward_ratio" in str(e.value).splitlines()[0]


def test_with_a_vertical_speed_limit_the_gate_waits_while_the_reference_climbs():
    gains = {**FAULTS_GAINS, "unload_inward_ratio": 0.8, "unload_inward_vz_m_s": 0.1}
    plain, radial = _unload(_robot1(FAULTS_GAINS), 5.0)
    steady, _ = _unload(_robot1(gains), 5.0)
    assert abs(_inward_n(dict(steady)[17.0], radial)) < 1e-9 < -_inward_n(dict(plain)[17.0], radial) - 3.0
    climbing = []
    for gain in (FAULTS_GAINS, gains):          # the same unloading while the reference climbs at 0.5 m/s
        c = _robot1(gain)
        orig = c.compute
        def compute(obs, ref, orig=orig):
            ref.q0_vel_m_s = np.array([0.0, 0.0, 0.5])
            return orig(obs, ref)
        c.compute = compute
        climbing.append(_unload(c, 5.0)[0])
    for (_, a), (_, b) in zip(*climbing):
        np.testing.assert_array_equal(a["acceleration_m_s2"], b["acceleration_m_s2"])
