"""AUTO.MISSION, AUTO.RTL and the geofence on the real World + AutopilotBank in lockstep, driven
by raw pymavlink over a memory pipe (sim/autopilot/navigator.py behind
sim/mavlink/mission_protocol.py). Distances are ground truth (World.state); the 0.5 m is the
issue's "reached within" tolerance. MAVSDK against `swarmlift sitl`: tests/test_mission_mavsdk.py."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from mission.loader import parse_mission
from protocol import frames
from protocol.px4_modes import MAIN_AUTO, SUB_AUTO_LOITER, SUB_AUTO_RTL, custom_mode
from protocol.transport import MemoryTransport
from sim.mavlink.endpoint import VehicleEndpoint
from sim.autopilot.api import FlightMode
from sim.world import World
from test_mavlink_endpoint import Peer

REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
REACH_M = 0.5


class Flight:
    """One free vehicle at home; `fly` steps the world in autopilot ticks, serving any pending
    mission upload and recording the true position."""

    def __init__(self, params=None):
        self.m = parse_mission({"name": "missionflight", "physics_rate_hz": 250, "autopilot_rate_hz": 125,
                                "payload": {"mass_kg": 1.0, "start_m": [-3.0, -3.0, 0.0]}, "world": {"wind": {"speed_m_s": 0.0, "turbulence": "none"}},
                                "robots": {"list": [{"start_m": [0.0, 0.0, 0.0], "attached": False}]}})
        self.world = World(self.m, seed=5)
        veh, end = MemoryTransport.pair()
        self.ep = VehicleEndpoint(0, self.world.autopilot, veh, self.m.home, gripper=lambda i, r: None)
        self.peer = Peer(end)
        self.track: list[np.ndarray] = []
        self.modes: list[int] = []
        self._items, self._served = [], 0
        for name, value in (params or {}).items():
            self.peer.mav.param_set_send(1, 1, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32)
        self.fly(0.5)

    def close(self):
        self.world.close()

    def geo(self, e, n):
        h = self.m.home
        lat, lon, _ = frames.enu_to_geodetic((e, n, 0.0), h.lat_deg, h.lon_deg, h.alt_m)
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    def upload(self, items, mission_type=0):
        """items: (command, (e, n, z), params) -> MISSION_ITEM_INT answers as they are requested."""
        self._items = [(1, 1, k, REL, cmd, 0, 1, *params, *self.geo(*en[:2]), en[2], mission_type)
                       for k, (cmd, en, params) in enumerate(items)]
        self._served = len(self.peer.rx)
        self.peer.mav.mission_count_send(1, 1, len(items), mission_type)

    def _serve(self):
        rx = self.peer.rx
        for m in rx[self._served:]:
            if m.get_type() == "MISSION_REQUEST_INT" and m.seq < len(self._items):
                self.peer.mav.mission_item_int_send(*self._items[m.seq])
        self._served = len(rx)

    def fly(self, dur, until=None):
        w = self.world
        for _ in range(int(round(dur / (w.dt_s * w.ap_every)))):
            self.ep.update(w.t_s)
            self.peer.poll()
            self._serve()
            w.step(w.ap_every)
            self.track.append(w.state().robot_pos_m[0].copy())
            self.modes.append(int(w.autopilot.mode[0]))
            if until is not None and until():
                return True
        return False

    def acks(self):
        return [a.type for a in self.peer.of("MISSION_ACK")]

    def texts(self):
        return [m.text for m in self.peer.of("STATUSTEXT")]

    def reached(self):
        return list(dict.fromkeys(m.seq for m in self.peer.of("MISSION_ITEM_REACHED")))

    def min_dist(self, p, since=0):
        return float(np.min(np.linalg.norm(np.array(self.track[since:]) - np.array(p), axis=1)))


WP = M.MAV_CMD_NAV_WAYPOINT
HOLD_NONE = (0.0, 0.3, 0.0, math.nan)           # no hold, acceptance radius 0.3 m, yaw unchanged


def test_mission_takeoff_waypoints_land_each_reached_and_bad_uploads_leave_it_flying():
    f = Flight()
    try:
        wps = [(4.0, 0.0, 2.5), (4.0, 3.0, 3.5), (0.0, 3.0, 2.5)]
        f.upload([(M.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 2.5), (0, 0, 0, math.nan))]
                 + [(WP, p, HOLD_NONE) for p in wps]
                 + [(M.MAV_CMD_NAV_LAND, (0.0, 3.0, 0.0), (0, 0, 0, math.nan))])
        f.fly(0.3)
        assert f.acks() == [M.MAV_MISSION_ACCEPTED]
        f.peer.command(M.MAV_CMD_DO_SET_MODE, 1, MAIN_AUTO, 4)               # AUTO.MISSION
        f.peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert f.fly(12.0, lambda: 1 in f.reached())
        # bad uploads in flight: refused, the mission goes on
        f.peer.mav.mission_count_send(1, 1, 501, 0)
        f.fly(0.1)
        f.upload([(WP, (1.0, 1.0, 2.0), HOLD_NONE), (WP, (1.0, 1.0, math.nan), HOLD_NONE)])
        f.fly(0.3)
        assert f.acks()[-2:] == [M.MAV_MISSION_NO_SPACE, M.MAV_MISSION_INVALID_PARAM7]
        assert f.fly(40.0, lambda: not f.world.autopilot.armed[0])
        assert [a for a in (f.peer.of("COMMAND_ACK")) if a.command == M.MAV_CMD_DO_SET_MODE][0].result == 0
        assert f.reached() == [0, 1, 2, 3, 4]
        for p in wps:
            assert f.min_dist(p) < REACH_M, (p, f.min_dist(p))
        end = f.track[-1]
        assert math.hypot(end[0] - 0.0, end[1] - 3.0) < REACH_M and end[2] < 0.3
        assert "Mission finished, landed" in f.texts()
        cur = [m.seq for m in f.peer.of("MISSION_CURRENT")]
        assert cur == sorted(cur) and cur[-1] == 4
        assert f.ep.stats.handler_errors == 0
    finally:
        f.close()


def test_geofence_breach_holds_before_the_fence():
    f = Flight({"GF_ACTION": 2})
    try:
        f.upload([(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, (0.0, 0.0, 0.0), (6.0, 0, 0, 0))], mission_type=1)
        f.fly(0.3)
        f.upload([(M.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 2.5), (0, 0, 0, math.nan)), (WP, (15.0, 0.0, 2.5), HOLD_NONE)])
        f.fly(0.3)
        assert f.acks() == [M.MAV_MISSION_ACCEPTED] * 2
        f.peer.command(M.MAV_CMD_DO_SET_MODE, 1, MAIN_AUTO, 4)
        f.peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        hold = custom_mode(MAIN_AUTO, SUB_AUTO_LOITER)
        assert f.fly(20.0, lambda: f.peer.of("HEARTBEAT")[-1].custom_mode == hold and f.track[-1][0] > 1.0)
        f.fly(6.0)
        x = np.array(f.track)[:, 0]
        assert "Geofence violated" in f.texts()
        # GF_PREDICT triggered Hold where the breach was predicted; the commander's P-loop hold
        # brakes past that point (docs/AUTOPILOT.md) and comes back to it, inside the fence
        assert x.max() < 6.0, x.max()
        hold_x = f.world.autopilot.commander.hold_pos[0, 0]
        assert hold_x < 6.0 - 1.0 and abs(x[-1] - hold_x) < 0.3      # back near it, inside (slow P-loop return)
        assert f.world.autopilot.armed[0]
        assert f.track[-1][2] > 2.0
    finally:
        f.close()


def test_geofence_return_flies_rtl_home_and_lands():
    f = Flight({"GF_ACTION": 3, "RTL_RETURN_ALT": 4.0, "RTL_DESCEND_ALT": 3.0, "RTL_LAND_DELAY": 0.0})
    try:
        square = [(-5.0, -5.0), (7.0, -5.0), (7.0, 7.0), (-5.0, 7.0)]
        f.upload([(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, (e, n, 0.0), (4, 0, 0, 0)) for e, n in square],
                 mission_type=1)
        f.fly(0.3)
        f.upload([(M.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 2.5), (0, 0, 0, math.nan)), (WP, (3.0, 3.0, 2.5), HOLD_NONE),
                  (WP, (12.0, 3.0, 2.5), HOLD_NONE)])
        f.fly(0.3)
        assert f.acks() == [M.MAV_MISSION_ACCEPTED] * 2
        f.peer.command(M.MAV_CMD_DO_SET_MODE, 1, MAIN_AUTO, 4)
        f.peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        rtl = custom_mode(MAIN_AUTO, SUB_AUTO_RTL)
        assert f.fly(25.0, lambda: f.peer.of("HEARTBEAT")[-1].custom_mode == rtl)
        k_rtl = len(f.track)
        assert f.fly(40.0, lambda: not f.world.autopilot.armed[0])
        tr = np.array(f.track)
        assert tr[:, 0].max() < 7.0                      # never out of the fence
        assert tr[k_rtl:, 2].max() > 3.6                 # climbed to RTL_RETURN_ALT (NAV_MC_ALT_RAD 0.8 below it at most... ~4)
        assert math.hypot(*tr[-1, :2]) < REACH_M and tr[-1, 2] < 0.3
        assert f.reached() == [0, 1] and "Geofence violated" in f.texts()
    finally:
        f.close()


def test_rtl_needs_a_flying_vehicle_and_mission_needs_a_mission():
    f = Flight()
    try:
        f.peer.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        f.peer.command(M.MAV_CMD_DO_SET_MODE, 1, MAIN_AUTO, 4)
        f.fly(0.1)
        res = [(a.command, a.result) for a in f.peer.of("COMMAND_ACK")]
        assert res == [(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_RESULT_DENIED), (M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED)]
        assert "Mode not available: no valid mission" in f.texts()
    finally:
        f.close()


def test_rtl_command_goes_to_the_closest_rally_point_and_lands_there():
    f = Flight({"RTL_RETURN_ALT": 3.5, "RTL_DESCEND_ALT": 2.5, "RTL_LAND_DELAY": 1.0})
    try:
        f.upload([(M.MAV_CMD_NAV_RALLY_POINT, (2.0, 6.0, 2.0), (0, 0, 0, 0)),
                  (M.MAV_CMD_NAV_RALLY_POINT, (-20.0, 0.0, 2.0), (0, 0, 0, 0))], mission_type=2)
        f.fly(0.3)
        f.upload([(M.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 2.0), (0, 0, 0, math.nan)),
                  (M.MAV_CMD_NAV_LOITER_UNLIM, (1.0, 7.0, 2.0), (0, 0, 0, math.nan))])
        f.fly(0.3)
        assert f.acks() == [M.MAV_MISSION_ACCEPTED] * 2
        f.peer.command(M.MAV_CMD_DO_SET_MODE, 1, MAIN_AUTO, 4)
        f.peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert f.fly(20.0, lambda: 1 in f.reached())               # loitering at (1, 7): rally (2, 6) is closer than home
        f.peer.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        k = len(f.track)
        assert f.fly(40.0, lambda: not f.world.autopilot.armed[0])
        assert [(a.command, a.result) for a in f.peer.of("COMMAND_ACK")][-1] == (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0)
        tr = np.array(f.track)
        assert tr[k:, 2].max() > 3.0                               # up to RTL_RETURN_ALT first
        assert math.hypot(tr[-1, 0] - 2.0, tr[-1, 1] - 6.0) < REACH_M and tr[-1, 2] < 0.3
        assert "RTL: land at destination" in f.texts()
    finally:
        f.close()


@pytest.mark.parametrize("action", [1, 4, 5])
def test_geofence_warning_terminate_land(action):
    """GF_ACTION 1: STATUSTEXT only, the mission flies on out of the fence; 4: flight
    termination (forced disarm in the air); 5: Land mode, landed inside the fence (x 3.03 m)."""
    f = Flight({"GF_ACTION": action})
    try:
        f.upload([(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, (0.0, 0.0, 0.0), (4.0, 0, 0, 0))], mission_type=1)
        f.fly(0.3)
        f.upload([(M.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 2.0), (0, 0, 0, math.nan)), (WP, (8.0, 0.0, 2.0), HOLD_NONE)])
        f.fly(0.3)
        f.peer.command(M.MAV_CMD_DO_SET_MODE, 1, MAIN_AUTO, 4)
        f.peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        ap = f.world.autopilot
        if action == 1:
            assert f.fly(25.0, lambda: 1 in f.reached())
            assert "Geofence violated" in f.texts() and f.min_dist((8.0, 0.0, 2.0)) < REACH_M
        elif action == 4:
            assert f.fly(25.0, lambda: not ap.armed[0])
            z_cut = f.track[-1][2]
            f.fly(0.1)                                                          # the STATUSTEXT goes out
            assert "Disarmed by geofence flight termination" in f.texts()
            assert z_cut > 1.0 and max(p[0] for p in f.track) < 4.0            # cut in the air, inside
        else:
            assert f.fly(30.0, lambda: not ap.armed[0])
            tr = np.array(f.track)
            # Land at the braking point: the P loop brakes 0.3 m past the fence line (peak 4.34 m)
            assert int(FlightMode.LAND) in f.modes and tr[:, 0].max() < 4.5 and tr[-1, 0] < 4.0 and tr[-1, 2] < 0.3
    finally:
        f.close()


def test_mission_rtl_item_returns_home_and_lands():
    f = Flight({"RTL_RETURN_ALT": 3.0, "RTL_DESCEND_ALT": 2.0})
    try:
        f.upload([(M.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 2.0), (0, 0, 0, math.nan)), (WP, (-3.0, 4.0, 2.0), HOLD_NONE),
                  (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, (0.0, 0.0, 0.0), (0, 0, 0, 0))])
        f.fly(0.3)
        f.peer.command(M.MAV_CMD_DO_SET_MODE, 1, MAIN_AUTO, 4)
        f.peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert f.fly(40.0, lambda: not f.world.autopilot.armed[0])
        assert f.reached() == [0, 1, 2] and int(FlightMode.RTL) in f.modes
        assert f.min_dist((-3.0, 4.0, 2.0)) < REACH_M
        assert math.hypot(*f.track[-1][:2]) < REACH_M and f.track[-1][2] < 0.3
    finally:
        f.close()
