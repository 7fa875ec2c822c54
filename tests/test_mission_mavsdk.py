"""MAVSDK 4.x (the project's binding), unmodified, against `swarmlift sitl` (a subprocess, UDP,
one free vehicle, up to 2x real time): mission upload, download equal to the upload, start, the
vehicle reaching every waypoint within 0.5 m (MAVSDK's own telemetry: the vehicle's estimate,
gnss noise 2 cm) with MISSION_CURRENT progress to the end; a geofence upload (inclusion circle)
whose breach, with GF_ACTION 2, stops the vehicle in Hold before the fence; RTL by
`action.return_to_launch` back to home and landed; mission and fence cleared. Real time:
generous timeouts (the flights themselves take ~45 s simulated)."""
from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path

import pytest

from protocol import frames
from sitl_process import HOME, free_vehicle_mission, running_sitl, wait_for

pytestmark = pytest.mark.timeout(300)
ROOT = Path(__file__).resolve().parent.parent
BASE = 24000 + (os.getpid() % 1000) * 10
MISSION = free_vehicle_mission("mission_mavsdk", 4, (-3.0, -3.0, 0.0))
WPS_EN = [(4.0, 0.0), (4.0, 4.0), (0.0, 4.0)]
ALT_M = 3.0
FENCE_R_M = 8.0




def _geo(e, n):
    lat, lon, _ = frames.enu_to_geodetic((e, n, 0.0), *HOME)
    return lat, lon


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    path = tmp_path_factory.mktemp("mission") / "mission.yaml"
    path.write_text(MISSION)
    with running_sitl(path, BASE, speed=2) as (proc, _lines):
        yield proc


def _flight(port, res):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.geofence import Circle, FenceType, Geofence, GeofenceData, Point
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    m.add_any_connection(f"udpin://127.0.0.1:{port}")
    s = m.first_autopilot(30.0)
    tel, act, mis, gf, prm = Telemetry(s), Action(s), Mission(s), Geofence(s), Param(s)
    wait_for(lambda: tel.health().is_armable, 30)
    for name, v in (("RTL_RETURN_ALT", 5.0), ("RTL_DESCEND_ALT", 3.0), ("MPC_LAND_SPEED", 1.0)):
        prm.set_param_float(name, v)
    prm.set_param_int("GF_ACTION", 2)
    items = [MissionItem(*_geo(e, n), ALT_M, speed_m_s=3.0, is_fly_through=False, acceptance_radius_m=0.3)
             for e, n in WPS_EN]
    mis.upload_mission(MissionPlan(items))
    down = mis.download_mission().mission_items
    res["down"] = [(d.latitude_deg, d.longitude_deg, d.relative_altitude_m, d.speed_m_s, d.acceptance_radius_m)
                   for d in down]
    track, progress = [], []

    def sample():
        p = tel.position_velocity_ned().position
        track.append((p.east_m, p.north_m, -p.down_m))
        pr = mis.mission_progress()
        progress.append((pr.current, pr.total))
        return False
    act.arm()
    mis.start_mission()
    res["finished"] = bool(wait_for(lambda: sample() or mis.is_mission_finished(), 120, 0.05))
    res["track"], res["progress"] = list(track), list(progress)
    # geofence: inclusion circle around home; a second mission flies out through it
    gf.upload_geofence(GeofenceData(circles=[Circle(Point(*_geo(0.0, 0.0)), FENCE_R_M, FenceType.INCLUSION)]))
    mis.upload_mission(MissionPlan([MissionItem(*_geo(16.0, 4.0), ALT_M, speed_m_s=3.0, acceptance_radius_m=0.3)]))
    mis.start_mission()
    wait_for(lambda: tel.flight_mode() == FlightMode.MISSION, 20)
    res["fence_hold"] = bool(wait_for(lambda: sample() or tel.flight_mode() == FlightMode.HOLD, 60))
    time.sleep(3.0)
    # the stop, not a wall-clock guess: under load the 2x SITL runs slower than asked
    res["stopped"] = bool(wait_for(lambda: math.hypot(tel.position_velocity_ned().velocity.north_m_s,
                                                      tel.position_velocity_ned().velocity.east_m_s) < 0.05, 20))
    track2 = []
    for _ in range(20):
        p = tel.position_velocity_ned().position
        track2.append((p.east_m, p.north_m, -p.down_m))
        time.sleep(0.05)
    res["fence_track"], res["after_hold"] = list(track[len(res["track"]):]), track2
    act.return_to_launch()
    res["rtl_mode"] = bool(wait_for(lambda: tel.flight_mode() == FlightMode.RETURN_TO_LAUNCH, 10))
    heights = []
    res["landed"] = bool(wait_for(lambda: heights.append(-tel.position_velocity_ned().position.down_m)
                               or tel.landed_state() == LandedState.ON_GROUND, 120))
    p = tel.position_velocity_ned().position
    res["home_end"], res["rtl_max_alt"] = (p.east_m, p.north_m, -p.down_m), max(heights)
    mis.clear_mission()
    gf.clear_geofence()
    res["after_clear"] = len(mis.download_mission().mission_items)


@pytest.fixture(scope="module")
def flight(sitl):
    res = {}

    def guard():
        try:
            t0 = time.monotonic()
            _flight(BASE, res)
            res["wall_s"] = time.monotonic() - t0
        except Exception as err:          # reported by the assertions below
            import traceback
            res["error"] = "".join(traceback.format_exception(err))
    th = threading.Thread(target=guard, daemon=True)
    th.start()
    th.join(280)
    return res


def test_mavsdk_mission_upload_download_start_reaches_each_waypoint(flight):
    assert "error" not in flight, flight.get("error")
    assert len(flight["down"]) == len(WPS_EN)
    for (lat, lon, alt, speed, rad), (e, n) in zip(flight["down"], WPS_EN):
        want = _geo(e, n)
        assert abs(lat - want[0]) < 2e-7 and abs(lon - want[1]) < 2e-7 and alt == pytest.approx(ALT_M)
        assert speed == pytest.approx(3.0) and rad == pytest.approx(0.3)
    assert flight["finished"]
    track = flight["track"]
    for e, n in WPS_EN:
        d = min(math.dist(p, (e, n, ALT_M)) for p in track)
        assert d < 0.5, ((e, n), d)
    prog = [c for c, t in flight["progress"] if t > 0]
    assert prog == sorted(prog) and prog[-1] == len(WPS_EN)           # MAVSDK counts finished as total


def test_mavsdk_geofence_breach_holds_and_rtl_lands_home(flight):
    assert "error" not in flight, flight.get("error")
    assert flight["fence_hold"] and flight["stopped"]
    out = max(math.hypot(p[0], p[1]) for p in flight["fence_track"] + flight["after_hold"])
    assert out < FENCE_R_M, out                                        # stopped inside the fence
    a, b = flight["after_hold"][0], flight["after_hold"][-1]
    assert math.dist(a, b) < 0.1                                       # holding still
    assert flight["rtl_mode"] and flight["landed"]
    assert flight["rtl_max_alt"] > 4.2                                 # climbed toward RTL_RETURN_ALT 5 m
    e, n, u = flight["home_end"]
    assert math.hypot(e, n) < 0.5 and u < 0.4
    assert flight["after_clear"] == 0
