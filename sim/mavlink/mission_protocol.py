"""The MAVLink mission protocol of one vehicle, as PX4's mavlink_mission.cpp runs it: upload
(MISSION_COUNT -> MISSION_REQUEST_INT -> MISSION_ITEM_INT ... -> MISSION_ACK), download
(MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT -> MISSION_ITEM_INT ... <- MISSION_ACK),
MISSION_CLEAR_ALL, MISSION_SET_CURRENT, and MISSION_CURRENT / MISSION_ITEM_REACHED, for the three
mission types (mission, fence, rally points). One transfer at a time per vehicle; timers on
simulated time: an unanswered request is repeated after 0.25 s, a transfer without traffic for
5 s is dropped ("Operation timeout").

Items are checked as they arrive (`check_item`, MAV_MISSION_RESULT codes) and, once all have
arrived, converted to the local ENU frame through `protocol.frames.geodetic_to_enu` around the
mission's home and handed to the navigator (`MissionStore`: `sim.autopilot.navigator.VehicleNav`).
Downloads return the items exactly as they were uploaded. docs/MAVLINK.md lists what is
supported and refused.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional, Protocol

from pymavlink.dialects.v20 import common as mavlink

from protocol import frames
from sim.autopilot.geofence import FenceCircle, FencePolygon, Geofence
from sim.autopilot.navigator import NavCmd, NavItem

M = mavlink
MISSION, FENCE, RALLY = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
# PX4 dataman capacities (dataman.h: DM_KEY_WAYPOINTS_OFFBOARD_x_MAX = the default
# CONFIG_NUM_MISSION_ITMES_SUPPORTED, DM_KEY_FENCE_POINTS_MAX, DM_KEY_SAFE_POINTS_MAX)
MAX_ITEMS = {MISSION: 500, FENCE: 64, RALLY: 32}
RETRY_TIMEOUT_S = 0.25         # MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT
PROTOCOL_TIMEOUT_S = 5.0       # MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT
CURRENT_PERIOD_S = 1.0         # MISSION_CURRENT (and the last ITEM_REACHED, 10 times) at 1 Hz
REACHED_REPEATS = 10
MAX_LOCAL_M = 1.0e5            # positions beyond this from home (local frame) are refused
MAX_ALT_M = 1.0e4

_GLOBAL = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT)
_GLOBAL_INT = (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_RELATIVE = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_POSITION_COMMANDS = frozenset(int(c) for c in (NavCmd.WAYPOINT, NavCmd.LOITER_UNLIM, NavCmd.LOITER_TIME,
                                                NavCmd.LAND, NavCmd.TAKEOFF, NavCmd.RETURN_TO_LAUNCH))
_MISSION_FRAME_COMMANDS = frozenset(int(c) for c in (NavCmd.RETURN_TO_LAUNCH, NavCmd.DELAY, NavCmd.DO_CHANGE_SPEED,
                                                     NavCmd.DO_LAND_START))
_POLYGON = (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
_CIRCLE = (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
_FENCE_COMMANDS = frozenset(_POLYGON + _CIRCLE + (M.MAV_CMD_NAV_FENCE_RETURN_POINT,))
_IDLE, _GETLIST, _SENDLIST = 0, 1, 2
_INVALID_PARAM = (M.MAV_MISSION_INVALID_PARAM1, M.MAV_MISSION_INVALID_PARAM2, M.MAV_MISSION_INVALID_PARAM3,
                  M.MAV_MISSION_INVALID_PARAM4)


class MissionStore(Protocol):
    """What the protocol needs of the vehicle's navigator (`sim.autopilot.navigator.VehicleNav`)."""
    current: int
    count: int
    mission_state: int

    def set_mission(self, items: list[NavItem], current: int = 0) -> None: ...
    def set_fence(self, fence: Geofence) -> None: ...
    def set_rally(self, points_m: list[tuple[float, float, float]]) -> None: ...
    def set_current(self, seq: int) -> bool: ...
    def pop_reached(self) -> list[int]: ...


@dataclass(frozen=True)
class WireItem:
    """A mission item as received: MISSION_ITEM_INT (`is_int`: x, y integers, 1e-7 deg in the
    global frames, whichever global frame it names, as PX4 reads them) or MISSION_ITEM (floats)."""
    frame: int
    command: int
    current: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: float
    y: float
    z: float
    is_int: bool = True


def check_item(item: WireItem, mission_type: int, int_mode: bool) -> int:
    """MAV_MISSION_RESULT of one item of `mission_type` (ACCEPTED when this vehicle takes it)."""
    frame, cmd = item.frame, item.command
    if mission_type == MISSION and cmd in _FENCE_COMMANDS | {M.MAV_CMD_NAV_RALLY_POINT}:
        return M.MAV_MISSION_ERROR                          # PX4: a fence/rally item in a mission
    global_frame = frame in _GLOBAL or (int_mode and frame in _GLOBAL_INT)
    if not global_frame and frame != M.MAV_FRAME_MISSION:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    for k, p in enumerate(item.params):
        if math.isinf(p):
            return _INVALID_PARAM[k]
    if mission_type == MISSION:
        ok = _POSITION_COMMANDS if global_frame else _MISSION_FRAME_COMMANDS
    elif mission_type == FENCE:
        ok = _FENCE_COMMANDS if global_frame else frozenset()
    else:
        ok = frozenset((M.MAV_CMD_NAV_RALLY_POINT,)) if global_frame else frozenset()
    if cmd not in ok:
        return M.MAV_MISSION_UNSUPPORTED
    if global_frame:
        lat, lon = _lat_lon(item)
        if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
            return M.MAV_MISSION_INVALID_PARAM5_X
        if not (math.isfinite(lon) and -180.0 <= lon <= 180.0):
            return M.MAV_MISSION_INVALID_PARAM6_Y
        if not math.isfinite(item.z) or abs(item.z) > MAX_ALT_M:
            return M.MAV_MISSION_INVALID_PARAM7
    if cmd in _POLYGON and int(item.params[0] + 0.5) < 3:
        return M.MAV_MISSION_ERROR                          # PX4: "Fence: too few vertices"
    if cmd in _CIRCLE and not (math.isfinite(item.params[0]) and item.params[0] > 0.0):
        return M.MAV_MISSION_INVALID_PARAM1
    return M.MAV_MISSION_ACCEPTED


def _lat_lon(item: WireItem) -> tuple[float, float]:
    if item.is_int:
        return item.x * 1e-7, item.y * 1e-7
    return float(item.x), float(item.y)


class _Converter:
    """Global items -> local ENU around home (the one conversion: protocol.frames)."""

    def __init__(self, home_lat_deg: float, home_lon_deg: float, home_alt_m: float):
        self.home = (float(home_lat_deg), float(home_lon_deg), float(home_alt_m))

    def enu(self, item: WireItem) -> Optional[tuple[float, float, float]]:
        """ENU of a global item, or None when it lies beyond MAX_LOCAL_M / MAX_ALT_M of home."""
        lat, lon = _lat_lon(item)
        alt = item.z + self.home[2] if item.frame in _RELATIVE else item.z
        e, n, u = (float(v) for v in frames.geodetic_to_enu(lat, lon, alt, *self.home))
        if abs(e) > MAX_LOCAL_M or abs(n) > MAX_LOCAL_M or abs(u) > MAX_ALT_M:
            return None
        return e, n, u


def to_nav_items(items: list[WireItem], conv: _Converter) -> list[NavItem]:
    out = []
    for it in items:
        pos = (math.nan, math.nan, math.nan)
        if it.frame != M.MAV_FRAME_MISSION and it.command != NavCmd.RETURN_TO_LAUNCH:
            e, n, u = conv.enu(it)
            if it.command in (NavCmd.TAKEOFF, NavCmd.LAND) and it.x == 0 and it.y == 0:
                e = n = math.nan                           # no position given: where the vehicle is
            pos = (e, n, u)
        out.append(NavItem(it.command, pos, it.params))
    return out


def to_fence(items: list[WireItem], conv: _Converter) -> Optional[Geofence]:
    """The fence areas, None if the polygons' vertex counts do not add up."""
    areas, k = [], 0
    while k < len(items):
        it = items[k]
        if it.command in _POLYGON:
            count = int(it.params[0] + 0.5)
            group = items[k:k + count]
            if len(group) < count or any(g.command != it.command or int(g.params[0] + 0.5) != count for g in group):
                return None
            areas.append(FencePolygon(tuple(conv.enu(g)[:2] for g in group),
                                      it.command == M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION))
            k += count
            continue
        if it.command in _CIRCLE:
            areas.append(FenceCircle(conv.enu(it)[:2], float(it.params[0]),
                                     it.command == M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION))
        k += 1
    return Geofence(tuple(areas))


class MissionProtocol:
    """One vehicle's mission manager. `handle(link, msg, t_s)` for the mission messages addressed
    to it (`link.mav` is the link's pymavlink MAVLink: replies go there); `poll(t_s, links)` every
    endpoint update for retries, timeouts, MISSION_CURRENT and MISSION_ITEM_REACHED."""

    def __init__(self, store: MissionStore, home_lat_deg: float, home_lon_deg: float, home_alt_m: float,
                 statustext: Callable[[int, str], None]):
        self.store, self.statustext = store, statustext
        self.conv = _Converter(home_lat_deg, home_lon_deg, home_alt_m)
        self.items: dict[int, list[WireItem]] = {MISSION: [], FENCE: [], RALLY: []}
        self.state, self.mission_type = _IDLE, MISSION
        self.partner = None                     # (link, sysid, compid)
        self.seq, self.count = 0, 0
        self.int_mode = True
        self.rx: list[WireItem] = []
        self.t_recv = self.t_sent = 0.0
        self._t_current = -math.inf
        self._last_current = -1
        self._last_reached, self._reached_sent = -1, REACHED_REPEATS
        self.results: list[int] = []            # every MISSION_ACK type sent (tests, diagnostics)

    # --- replies -----------------------------------------------------------------------------
    def _ack(self, link, sysid: int, compid: int, result: int, mission_type: Optional[int] = None) -> None:
        mav = link.mav
        mt = self.mission_type if mission_type is None else mission_type
        mav.send(mav.mission_ack_encode(sysid, compid, result, mt))
        self.results.append(result)

    def _request(self, t_s: float) -> None:
        link, sysid, compid = self.partner
        mav = link.mav
        if self.int_mode:
            mav.send(mav.mission_request_int_encode(sysid, compid, self.seq, self.mission_type))
        else:
            mav.send(mav.mission_request_encode(sysid, compid, self.seq, self.mission_type))
        self.t_sent = t_s

    def _send_item(self, link, sysid: int, compid: int, seq: int, int_mode: bool) -> None:
        it = self.items[self.mission_type][seq]
        mav = link.mav
        current = int(self.mission_type == MISSION and seq == self.store.current)
        x, y, frame = it.x, it.y, it.frame
        global_frame = frame != M.MAV_FRAME_MISSION
        if int_mode:
            if global_frame and not it.is_int:            # float degrees -> 1e-7 deg
                x, y = int(round(x * 1e7)), int(round(y * 1e7))
            msg = mav.mission_item_int_encode(sysid, compid, seq, frame, it.command, current, it.autocontinue,
                                              *it.params, int(x), int(y), it.z, self.mission_type)
        else:
            if global_frame and it.is_int:
                x, y = x * 1e-7, y * 1e-7
            if frame in _GLOBAL_INT:
                frame = M.MAV_FRAME_GLOBAL if frame == M.MAV_FRAME_GLOBAL_INT else M.MAV_FRAME_GLOBAL_RELATIVE_ALT
            msg = mav.mission_item_encode(sysid, compid, seq, frame, it.command, current, it.autocontinue,
                                          *it.params, float(x), float(y), it.z, self.mission_type)
        mav.send(msg)

    # --- messages ------------------------------------------------------------------------------
    def handle(self, link, msg, t_s: float) -> None:
        h = {"MISSION_COUNT": self._count, "MISSION_ITEM_INT": self._item, "MISSION_ITEM": self._item,
             "MISSION_REQUEST_LIST": self._request_list, "MISSION_REQUEST_INT": self._request_item,
             "MISSION_REQUEST": self._request_item, "MISSION_ACK": self._client_ack,
             "MISSION_CLEAR_ALL": self._clear_all, "MISSION_SET_CURRENT": self._set_current}[msg.get_type()]
        h(link, msg, t_s)

    def _is_partner(self, link, msg) -> bool:
        return self.partner is not None and self.partner[0] is link and \
            (msg.get_srcSystem(), msg.get_srcComponent()) == self.partner[1:]

    def _count(self, link, msg, t_s):
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        mt, count = int(msg.mission_type), int(msg.count)
        if self.state == _GETLIST:
            self.t_recv = t_s
            if not self._is_partner(link, msg):
                self._ack(link, *src, M.MAV_MISSION_ERROR, mt)
                return
            if self.seq == 0:                  # our first request was lost: ask again
                self._request(t_s)
                return
            self.statustext(M.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: Busy")
            self._ack(link, *src, M.MAV_MISSION_ERROR)
            return
        if self.state != _IDLE:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "WPM: IGN MISSION_COUNT: Busy")
            self._ack(link, *src, M.MAV_MISSION_ERROR, mt)
            return
        self.t_recv = t_s
        if mt not in MAX_ITEMS:
            self._ack(link, *src, M.MAV_MISSION_INVALID, mt)
            return
        self.mission_type, self.partner = mt, (link, *src)
        if count > MAX_ITEMS[mt]:
            self.statustext(M.MAV_SEVERITY_CRITICAL, f"Mission refused: {count} items, at most {MAX_ITEMS[mt]}")
            self._ack(link, *src, M.MAV_MISSION_NO_SPACE)
            return
        if count == 0:
            self._store(mt, [])
            self._ack(link, *src, M.MAV_MISSION_ACCEPTED)
            return
        # every upload starts with MISSION_REQUEST_INT (PX4 keeps the last transfer's mode: a
        # legacy client would make the next MAVSDK upload get MISSION_REQUEST and fail)
        self.state, self.seq, self.count, self.rx, self.int_mode = _GETLIST, 0, count, [], True
        self._request(t_s)

    def _item(self, link, msg, t_s):
        int_mode = msg.get_type() == "MISSION_ITEM_INT"
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if not self._is_partner(link, msg):
            self.statustext(M.MAV_SEVERITY_CRITICAL, "REJ. MIS ITEM: partner id mismatch")
            return
        if int(msg.mission_type) != self.mission_type:
            self._ack(link, *src, M.MAV_MISSION_ERROR)
            return
        if self.state == _IDLE:
            if self.seq == int(msg.seq) + 1:   # the last item again: our ACK was lost
                self._ack(link, *src, M.MAV_MISSION_ACCEPTED)
            else:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "IGN MISSION_ITEM: No transfer")
                self._ack(link, *src, M.MAV_MISSION_ERROR)
            return
        if self.state != _GETLIST:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "IGN MISSION_ITEM: Busy")
            self._ack(link, *src, M.MAV_MISSION_ERROR)
            return
        self.t_recv = t_s
        if int(msg.seq) != self.seq:
            return                             # PX4 ignores it; the retry asks for the right one
        self.int_mode = int_mode
        item = WireItem(int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue),
                        (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)),
                        int(msg.x) if int_mode else float(msg.x), int(msg.y) if int_mode else float(msg.y),
                        float(msg.z), int_mode)
        result = check_item(item, self.mission_type, int_mode)
        if result == M.MAV_MISSION_ACCEPTED and item.frame != M.MAV_FRAME_MISSION \
                and item.command != NavCmd.RETURN_TO_LAUNCH and self.conv.enu(item) is None:
            lat, lon = _lat_lon(item)
            far = frames.geodetic_to_enu(lat, lon, 0.0, *self.conv.home)
            result = M.MAV_MISSION_INVALID_PARAM5_X if abs(far[1]) > MAX_LOCAL_M else \
                M.MAV_MISSION_INVALID_PARAM6_Y if abs(far[0]) > MAX_LOCAL_M else M.MAV_MISSION_INVALID_PARAM7
        if result != M.MAV_MISSION_ACCEPTED:
            self.statustext(M.MAV_SEVERITY_CRITICAL, f"IGN MISSION_ITEM: Invalid item {self.seq} (result {result})")
            self._ack(link, *src, result)
            self.state = _IDLE
            return
        self.rx.append(item)
        self.seq += 1
        if self.seq < self.count:
            self._request(t_s)
            return
        self.state = _IDLE
        ok = self._store(self.mission_type, self.rx)
        self._ack(link, *src, M.MAV_MISSION_ACCEPTED if ok else M.MAV_MISSION_ERROR)

    def _store(self, mt: int, items: list[WireItem]) -> bool:
        """Hand a complete list to the navigator; False (nothing changed) if it is inconsistent."""
        if mt == FENCE:
            fence = to_fence(items, self.conv)
            if fence is None:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Geofence refused: polygon vertex counts do not match")
                return False
            self.store.set_fence(fence)
        elif mt == RALLY:
            self.store.set_rally([self.conv.enu(it) for it in items])
        else:
            current = next((k for k, it in enumerate(items) if it.current), 0)
            self.store.set_mission(to_nav_items(items, self.conv), current)
            self._last_reached, self._reached_sent, self._last_current = -1, REACHED_REPEATS, -1
        self.items[mt] = list(items)
        return True

    def _request_list(self, link, msg, t_s):
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        mt = int(msg.mission_type)
        if self.state == _SENDLIST and self.seq == self.count:
            self.state = _IDLE                 # the last download finished without its ACK
        if mt not in MAX_ITEMS:
            self._ack(link, *src, M.MAV_MISSION_INVALID, mt)
            return
        if self.state == _IDLE or (self.state == _SENDLIST and mt == self.mission_type and self._is_partner(link, msg)):
            self.t_recv = t_s
            self.state, self.mission_type, self.partner = _SENDLIST, mt, (link, *src)
            self.seq, self.count = 0, len(self.items[mt])
            link.mav.send(link.mav.mission_count_encode(*src, self.count, mt))
            self.t_sent = t_s
            if self.count == 0:
                self.state = _IDLE
            return
        self.statustext(M.MAV_SEVERITY_INFO, "Mission download request ignored, already active")

    def _request_item(self, link, msg, t_s):
        int_mode = msg.get_type() == "MISSION_REQUEST_INT"
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if not self._is_partner(link, msg):
            if self.state != _IDLE:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: partner id mismatch")
            return                             # idle: PX4 ignores stray requests silently
        if self.state != _SENDLIST:
            if self.state == _GETLIST:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: Busy")
            return
        if int(msg.mission_type) != self.mission_type:
            return
        self.t_recv = t_s
        seq = int(msg.seq)
        if seq == self.seq and self.seq < self.count:
            self.seq += 1
        elif seq != self.seq - 1 or seq < 0:
            self.state = _IDLE
            self.statustext(M.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: Req. WP was unexpected")
            self._ack(link, *src, M.MAV_MISSION_ERROR)
            return
        if seq >= len(self.items[self.mission_type]):
            self.state = _IDLE
            self._ack(link, *src, M.MAV_MISSION_ERROR)
            return
        self._send_item(link, *src, seq, int_mode)
        self.t_sent = t_s

    def _client_ack(self, link, msg, t_s):
        if not self._is_partner(link, msg):
            return
        if self.state == _SENDLIST and int(msg.mission_type) == self.mission_type:
            self.state = _IDLE
        elif self.state == _GETLIST and int(msg.type) == M.MAV_MISSION_OPERATION_CANCELLED:
            self.state = _IDLE
        elif self.state == _GETLIST and int(msg.type) == M.MAV_MISSION_UNSUPPORTED:
            self.int_mode = not self.int_mode  # the client cannot do this request type: the other one
            self.t_recv = t_s
            self._request(t_s)

    def _clear_all(self, link, msg, t_s):
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.state != _IDLE:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "WPM: IGN CLEAR CMD: Busy")
            return
        mt = int(msg.mission_type)
        types = list(MAX_ITEMS) if mt == M.MAV_MISSION_TYPE_ALL else [mt] if mt in MAX_ITEMS else []
        if not types:
            self._ack(link, *src, M.MAV_MISSION_INVALID, mt)
            return
        for k in types:
            self._store(k, [])
        self._ack(link, *src, M.MAV_MISSION_ACCEPTED, mt)

    def _set_current(self, link, msg, t_s):
        if self.state != _IDLE:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "WPM: IGN WP CURR CMD: Busy")
            return
        if not self.store.set_current(int(msg.seq)):
            self.statustext(M.MAV_SEVERITY_CRITICAL, "WPM: WP CURR CMD: Not in list")

    # --- periodic ------------------------------------------------------------------------------
    def poll(self, t_s: float, links) -> None:
        if self.state == _GETLIST and t_s - self.t_sent > RETRY_TIMEOUT_S:
            self._request(t_s)
        elif self.state != _IDLE and t_s - self.t_recv > PROTOCOL_TIMEOUT_S:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Operation timeout")
            self.state = _IDLE
        store = self.store
        count = store.count
        if count == 0 and self._last_current < 0:
            return                             # no mission yet: nothing to report
        reached = store.pop_reached()
        cur = store.current
        due = t_s - self._t_current >= CURRENT_PERIOD_S - 1e-9
        if cur != self._last_current or due:
            self._last_current, self._t_current = cur, t_s
            for link in links:
                link.mav.send(link.mav.mission_current_encode(cur, count if count > 0 else 65535, store.mission_state))
        for seq in reached:
            for link in links:
                link.mav.send(link.mav.mission_item_reached_encode(seq))
            self._last_reached, self._reached_sent = seq, 0
        if due and not reached and self._last_reached >= 0 and self._reached_sent < REACHED_REPEATS:
            self._reached_sent += 1
            for link in links:
                link.mav.send(link.mav.mission_item_reached_encode(self._last_reached))
