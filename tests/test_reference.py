"""The ruckig formation-centre reference: goals one at a time, limits, offsets, determinism."""
from __future__ import annotations

import numpy as np
import pytest

from flightstack.control import make_reference
from flightstack.plan import build_plan
from mission.loader import load_mission
from tests.pointmass import make_mission


def sample_all(ref, t_end, dt=0.02):
    ts = np.arange(0.0, t_end, dt)
    s = [ref.sample(t) for t in ts]
    return ts, np.array([x.payload_ref_m for x in s]), np.array([x.q0_vel_m_s for x in s]), \
        np.array([x.q0_acc_m_s2 for x in s]), np.array([x.q0_m for x in s])


def test_lift_goto_hold_respects_limits_and_reaches_goals():
    m = make_mission(goals=[{"type": "lift", "altitude_m": 5.0}, {"type": "goto", "position_m": [20.0, 5.0, 6.0]},
                            {"type": "hold", "duration_s": 3.0}],
                     controller={"max_speed_m_s": 1.2, "max_accel_m_s2": 0.5, "max_jerk_m_s3": 1.0})
    ref = make_reference(build_plan(m, 1))
    ts, p, v, a, q0 = sample_all(ref, 60.0)
    assert np.all(np.linalg.norm(v, axis=1) <= 1.2 + 1e-6)       # speed, not per axis
    assert np.all(np.linalg.norm(a, axis=1) <= 0.5 + 1e-6)
    assert np.allclose(p[-1], [20.0, 5.0, 6.0], atol=1e-6)
    assert np.allclose(q0 - p, [0.0, 0.0, ref.node_offset_m])    # q_0 = payload ref + node offset
    # before transport_start_s the reference waits at the payload's start (centre on the ground)
    assert np.allclose(p[ts < 1.0], [0.0, 0.0, 0.125])
    # the lift is vertical: x, y unchanged until the goto starts
    k_lift = np.argmax(p[:, 2] > 4.999)
    assert np.allclose(p[:k_lift, :2], 0.0)
    # the goto is a straight line from (0,0,5) to (20,5,6)
    seg = p[k_lift:]
    d = np.array([20.0, 5.0, 1.0]) / np.linalg.norm([20.0, 5.0, 1.0])
    off = (seg - [0, 0, 5.0]) - np.outer((seg - [0, 0, 5.0]) @ d, d)
    assert np.max(np.linalg.norm(off, axis=1)) < 1e-3


def test_speed_is_capped_at_the_papers_maximum():
    m = make_mission(goals=[{"type": "goto", "position_m": [30.0, 0.0, 0.125]}],
                     controller={"max_speed_m_s": 5.0, "max_accel_m_s2": 2.0, "max_jerk_m_s3": 5.0})
    _, _, v, _, _ = sample_all(make_reference(build_plan(m, 1)), 40.0)
    assert np.max(np.linalg.norm(v, axis=1)) == pytest.approx(1.6, abs=1e-6)


def test_hold_duration_and_markers():
    m = make_mission(goals=[{"type": "lift", "altitude_m": 2.0}, {"type": "hold", "duration_s": 4.0},
                            {"type": "goto", "position_m": [3.0, 0, 2.0]}, {"type": "release"}, {"type": "land"}])
    ref = make_reference(build_plan(m, 1))
    t_hold = None
    for t in np.arange(0, 40, 0.02):
        ref.sample(t)
        if ref.status.kind == "hold" and t_hold is None:
            t_hold = t
        if ref.status.kind == "goto":
            assert t - t_hold == pytest.approx(4.0, abs=0.05)
            break
    for t in np.arange(t, 40, 0.02):
        s = ref.sample(t)
    assert ref.status.release_reached and ref.status.land_reached and ref.status.kind == "done"
    assert np.allclose(s.payload_ref_m, [3.0, 0.0, 2.0])


def test_lower_puts_payload_bottom_on_platform_top():
    m = load_mission("mission/five_robots_terrace.yaml")
    ref = make_reference(build_plan(m, 1))
    _, p, _, _, _ = sample_all(ref, 170.0, dt=0.1)
    top = m.platform("terrace").top_z_m
    assert p[-1][2] - m.payload.size_m[2] / 2 == pytest.approx(top, abs=1e-6)
    assert np.allclose(p[-1][:2], [34.0, 0.0], atol=1e-6)
    assert ref.status.release_reached


def test_identical_on_every_robot_whatever_the_sampling():
    """Two robots sampling at different instants (jitter, late start, a gap) agree exactly at
    common times: the reference depends only on the mission and the clock."""
    m = make_mission(goals=[{"type": "lift", "altitude_m": 4.0}, {"type": "goto", "position_m": [8.0, -3.0, 4.0]}])
    a, b = make_reference(build_plan(m, 1)), make_reference(build_plan(m, 3))
    rng = np.random.default_rng(0)
    tb = np.sort(rng.uniform(0, 30, 400))
    ta = np.arange(0, 30, 0.02)
    sa = {round(t, 6): a.sample(t).q0_m for t in ta}
    for t in tb:
        b.sample(t)
    late = make_reference(build_plan(m, 2))
    for t in (12.0, 25.0):
        k = round(np.floor(t / 0.02 + 1e-9) * 0.02, 6)
        assert np.array_equal(late.sample(t).q0_m, sa[k])
    assert np.array_equal(b.sample(29.98).q0_m, sa[round(29.98, 6)])
