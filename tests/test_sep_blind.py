"""`controller.gains.sep_blind_scale`: the barrier against a neighbour above this robot and outside
that neighbour's LiDAR view (this robot below its lower edge) is scaled; a neighbour that can see
this robot is unchanged (docs/CONTROL.md "The upper robot that cannot see")."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control.types import Neighbour
from tests.test_handover_ring import FAULTS_GAINS, _hanging, _robot1


def _separation(scale: float, dz_m: float, closing_m_s: float = 0.5, down_share: float = 0.0) -> np.ndarray:
    """Robot 1's barrier term against one neighbour 1.0 m away horizontally (inside the 1.34 m
    barrier of the 1.2 m ring) and dz_m higher, closing at closing_m_s."""
    c = _robot1(dict(FAULTS_GAINS, sep_blind_scale=scale, sep_blind_down_share=down_share))
    obs, ref = _hanging(c, float(c.design.radius_m[0]), rise_m=0.0)
    tangent = np.array([-math.sin(float(c.design.azimuth_rad[0])), math.cos(float(c.design.azimuth_rad[0])), 0.0])
    nb = np.asarray(obs.position_m) + 1.0 * tangent + [0.0, 0.0, dz_m]
    obs.neighbours = [Neighbour(track_id=7, position_m=nb, velocity_m_s=-closing_m_s * tangent)]
    c.reset()
    return np.asarray(c.compute(obs, ref).terms["separation"])


def test_the_barrier_doubles_against_a_neighbour_that_cannot_see_this_robot():
    # 0.5 m higher at 1.0 m: this robot 26.6 deg below the neighbour's level, its LiDAR stops at -7 deg
    base, blind = _separation(0.0, 0.5), _separation(2.0, 0.5)
    assert np.linalg.norm(base) > 5.0
    np.testing.assert_allclose(blind, 2.0 * base, rtol=1e-12)
    np.testing.assert_allclose(_separation(1.0, 0.5), base, rtol=1e-12)          # 1 = off
    # 0.1 m higher: -5.7 deg, inside the neighbour's view: its own barrier acts, nothing added
    np.testing.assert_allclose(_separation(2.0, 0.1), _separation(0.0, 0.1), rtol=1e-12)
    # the neighbour below (this robot is the upper one): unchanged
    np.testing.assert_allclose(_separation(2.0, -0.5), _separation(0.0, -0.5), rtol=1e-12)
    assert _separation(2.0, -0.5)[2] == 0.0 and blind[2] == 0.0                # horizontal (sep_z_weight 0)


def test_the_edge_follows_the_sensor_fov():
    c = _robot1(dict(FAULTS_GAINS, sep_blind_scale=2.0))
    assert float(c.params["blind_tan"]) == pytest.approx(math.tan(math.radians(7.0)), rel=1e-12)


def test_the_added_share_can_push_the_lower_robot_down():
    """sep_blind_down_share 1: sideways as without the scale, the added part straight down."""
    base = _separation(0.0, 0.5)
    sep = _separation(2.0, 0.5, down_share=1.0)
    np.testing.assert_allclose(sep[:2], base[:2], rtol=1e-12)
    assert sep[2] == pytest.approx(-np.linalg.norm(base), rel=1e-12)
