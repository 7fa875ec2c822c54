"""MAVSDK (the project's binding) against `swarmlift sitl` (a subprocess, real time, UDP on
127.0.0.1, one free vehicle): the calls of MAVSDK's goto / orbit / attitude-offboard examples.

take off -> action.goto_location 8 m north -> action.set_current_speed 2 m/s and goto back ->
action.do_orbit (r 3 m, 1.5 m/s, facing the centre) -> offboard.set_attitude (hover, then 5 deg
nose down) -> hold -> land. Positions are MAVSDK's own telemetry (the autopilot's estimate).
Real time on a shared machine: the world may lag the wall clock, so timeouts are generous and
the speed check is a band; the lockstep twin with tight numbers is tests/test_guided_flight.py.
"""
from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from protocol import frames
from sitl_process import HOME, free_vehicle_mission, running_sitl, wait_for

pytest.importorskip("mavsdk")
pytestmark = pytest.mark.timeout(420)
ROOT = Path(__file__).resolve().parent.parent
BASE = 23000 + (os.getpid() % 1500) * 10
MISSION = free_vehicle_mission("guided_mavsdk", 5, (10.0, 10.0, 0.0))




@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    path = tmp_path_factory.mktemp("sitl") / "guided.yaml"
    path.write_text(MISSION)
    with running_sitl(path, BASE, speed=1) as (proc, _lines):
        yield proc


@pytest.fixture(scope="module")
def flight(sitl):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action, OrbitYawBehavior
    from mavsdk.plugins.offboard import Attitude, Offboard
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    m.add_any_connection(f"udpin://127.0.0.1:{BASE}")
    s = m.first_autopilot(60.0)
    assert s is not None
    tel, act, off, prm = Telemetry(s), Action(s), Offboard(s), Param(s)
    out = {}

    def ned():
        x = tel.position_velocity_ned()
        return (np.array([x.position.north_m, x.position.east_m, x.position.down_m]),
                np.array([x.velocity.north_m_s, x.velocity.east_m_s, x.velocity.down_m_s]))

    def geo(p_ned):
        lat, lon, alt = frames.enu_to_geodetic(frames.ned_to_enu(p_ned), *HOME)
        return lat, lon, alt

    assert wait_for(lambda: tel.health().is_armable, 60)
    act.set_takeoff_altitude(3.0)
    act.arm()
    act.takeoff()
    assert wait_for(lambda: tel.flight_mode() == FlightMode.HOLD and -ned()[0][2] > 2.5, 90)
    time.sleep(1.0)
    p0 = ned()[0]
    # goto_location: 8 m north
    t1 = p0 + np.array([8.0, 0.0, 0.0])
    act.goto_location(*geo(t1), 0.0)
    out["goto_mode"] = wait_for(lambda: tel.flight_mode() == FlightMode.HOLD, 5) is not None
    wait_for(lambda: np.linalg.norm(ned()[0] - t1) < 0.3 and np.linalg.norm(ned()[1]) < 0.2, 60)
    out["goto_err_m"] = float(np.linalg.norm(ned()[0] - t1))
    # set_current_speed 2 m/s, goto back
    act.set_current_speed(2.0)
    act.goto_location(*geo(p0), 0.0)
    speeds, t_end = [], time.monotonic() + 60
    while time.monotonic() < t_end and np.linalg.norm(ned()[0] - p0) > 0.3:
        speeds.append(float(np.hypot(*ned()[1][:2])))
        time.sleep(0.05)
    wait_for(lambda: np.linalg.norm(ned()[1]) < 0.2, 20)
    out["goto2_err_m"] = float(np.linalg.norm(ned()[0] - p0))
    out["goto2_peak_m_s"] = max(speeds) if speeds else 0.0
    # do_orbit: centre 3 m east, clockwise 1.5 m/s, facing the centre
    c = p0 + np.array([0.0, 3.0, 0.0])
    lat, lon, _ = geo(c)
    act.do_orbit(3.0, 1.5, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat, lon, math.nan)
    time.sleep(5.0)                                  # approach
    out["orbit_mode"] = tel.flight_mode().name
    log, t_end = [], time.monotonic() + 15.0
    while time.monotonic() < t_end:
        p = ned()[0]
        log.append((time.monotonic(), p[0] - c[0], p[1] - c[1]))
        time.sleep(0.05)
    out["orbit_log"] = np.array(log)
    act.hold()
    wait_for(lambda: tel.flight_mode() == FlightMode.HOLD and np.linalg.norm(ned()[1]) < 0.3, 20)
    # offboard attitude: hover at MPC_THR_HOVER with an altitude loop on the thrust, then pitch
    hover = prm.get_param_float("MPC_THR_HOVER")
    alt0 = -ned()[0][2]

    def att(pitch_deg):
        p, v = ned()
        thrust = hover / math.cos(math.radians(pitch_deg)) + 0.05 * (alt0 + p[2]) + 0.05 * v[2]
        off.set_attitude(Attitude(0.0, pitch_deg, 0.0, min(max(thrust, 0.0), 1.0)))
    att(0.0)
    time.sleep(0.5)
    off.start()
    out["att_mode"] = wait_for(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 10) is not None
    t_end = time.monotonic() + 3.0
    while time.monotonic() < t_end:
        att(0.0)
        time.sleep(0.05)
    v0 = ned()[1]
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        att(-5.0)
        time.sleep(0.05)
    out["att_dv"] = ned()[1] - v0
    out["att_alt_err_m"] = abs(-ned()[0][2] - alt0)
    off.stop()
    out["hold_after"] = wait_for(lambda: tel.flight_mode() == FlightMode.HOLD, 10) is not None
    act.land()
    m.destroy() if hasattr(m, "destroy") else None
    return out


def test_mavsdk_goto_location_reaches_the_target(flight):
    assert flight["goto_mode"]
    assert flight["goto_err_m"] < 0.5
    assert flight["goto2_err_m"] < 0.5
    assert 1.6 < flight["goto2_peak_m_s"] < 2.6             # set_current_speed 2 m/s (band: real time)


def test_mavsdk_orbit_radius_and_direction(flight):
    assert flight["orbit_mode"] == "POSCTL"                 # MAVSDK has no ORBIT: PX4's POSCTL/ORBIT reads so
    a = flight["orbit_log"]
    radius = np.hypot(a[:, 1], a[:, 2])
    assert abs(radius.mean() - 3.0) < 0.3
    ang = np.unwrap(np.arctan2(a[:, 2], a[:, 1]))           # NED: atan2(east, north) grows clockwise
    assert ang[-1] - ang[0] > 0.5 * 1.5 / 3.0 * (a[-1, 0] - a[0, 0])


def test_mavsdk_attitude_offboard_pitch_moves_north(flight):
    assert flight["att_mode"] and flight["hold_after"]
    dv = flight["att_dv"]
    assert dv[0] > 0.6 and abs(dv[1]) < 0.4                 # nose down -> north (NED x)
    assert flight["att_alt_err_m"] < 0.8
