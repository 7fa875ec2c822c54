"""The MAVLink mission protocol (sim/mavlink/mission_protocol.py) with raw pymavlink messages on
a memory pipe to an endpoint over the fake bank: upload, download, clear, set-current, the three
mission types, PX4's MAV_MISSION_RESULT codes for bad input, the retry and timeout timers, and
the vehicle still answering afterwards. Flights are in tests/test_mission_flight.py."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from protocol import frames
from sim.autopilot.geofence import FenceCircle, FencePolygon
from sim.mavlink.mission_protocol import MAX_ITEMS
from test_mavlink_endpoint import HOME, make, run

REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def geo(e, n):
    lat, lon, _ = frames.enu_to_geodetic((e, n, 0.0), HOME.lat_deg, HOME.lon_deg, HOME.alt_m)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def item(seq, cmd=M.MAV_CMD_NAV_WAYPOINT, en=(0.0, 0.0), z=5.0, frame=REL, params=(0.0, 0.5, 0.0, math.nan),
         mission_type=0, xy=None):
    x, y = geo(*en) if xy is None else xy
    return (1, 1, seq, frame, cmd, 0, 1, *params, x, y, z, mission_type)


class Session:
    def __init__(self, **kw):
        self.bank, self.ep, self.peer, _ = make(**kw)
        self.t = 0.0

    def step(self, dur=0.02):
        self.t = run(self.ep, self.peer, self.t, dur)

    def new(self, mtype):
        n = len(self.peer.rx)
        self.step()
        return [m for m in self.peer.rx[n:] if m.get_type() == mtype]

    def upload(self, items, mission_type=0, count=None):
        """Answer every MISSION_REQUEST_INT with the item asked for; the MISSION_ACK types seen."""
        n0 = len(self.peer.rx)
        self.peer.mav.mission_count_send(1, 1, len(items) if count is None else count, mission_type)
        answered = n0
        for _ in range(len(items) + 3):
            self.step()
            for m in self.peer.rx[answered:]:
                if m.get_type() == "MISSION_REQUEST_INT" and m.seq < len(items):
                    self.peer.mav.mission_item_int_send(*items[m.seq])
            answered = len(self.peer.rx)
        return [a.type for a in self.peer.rx[n0:] if a.get_type() == "MISSION_ACK"]

    def download(self, mission_type=0):
        n0 = len(self.peer.rx)
        self.peer.mav.mission_request_list_send(1, 1, mission_type)
        self.step()
        count = [m for m in self.peer.rx[n0:] if m.get_type() == "MISSION_COUNT"][0].count
        out = []
        for seq in range(count):
            self.peer.mav.mission_request_int_send(1, 1, seq, mission_type)
            got = self.new("MISSION_ITEM_INT")
            out.append(got[0])
        self.peer.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, mission_type)
        self.step()
        return count, out


def test_upload_download_clear_and_set_current():
    s = Session()
    items = [item(0, M.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0), 3.0, params=(0.0, 0.0, 0.0, math.nan)),
             item(1, en=(10.0, 0.0), z=3.0), item(2, en=(10.0, -20.0), z=4.5),
             item(3, M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION, params=(1.0, 2.0, -1.0, 0.0), xy=(0, 0), z=0.0),
             item(4, M.MAV_CMD_NAV_LAND, (10.0, -20.0), 0.0, params=(0.0, 0.0, 0.0, math.nan))]
    acks = s.upload(items)
    assert acks == [M.MAV_MISSION_ACCEPTED]
    ack = s.peer.of("MISSION_ACK")[-1]
    assert (ack.target_system, ack.target_component, ack.mission_type) == (245, 190, 0)
    nav = s.bank.navs[0].items
    assert [it.command for it in nav] == [22, 16, 16, 178, 21]
    assert nav[1].pos_m == pytest.approx((10.0, 0.0, 3.0), abs=0.02)      # 1e-7 deg ~ 1 cm
    assert nav[2].pos_m == pytest.approx((10.0, -20.0, 4.5), abs=0.02)
    assert math.isnan(nav[3].pos_m[0]) and nav[3].params[1] == 2.0
    # download equals upload, field by field
    count, down = s.download()
    assert count == 5
    for sent, got in zip(items, down):
        assert (got.seq, got.frame, got.command, got.autocontinue, got.x, got.y, got.mission_type) == \
            (sent[2], sent[3], sent[4], sent[6], sent[11], sent[12], 0)
        for a, b in zip((got.param1, got.param2, got.param3, got.param4, got.z), sent[7:11] + (sent[13],)):
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b)
    assert [m.current for m in down] == [1, 0, 0, 0, 0]
    # MISSION_CURRENT at 1 Hz once there is a mission; SET_CURRENT moves it
    s.step(1.0)
    cur = s.peer.of("MISSION_CURRENT")[-1]
    assert (cur.seq, cur.total) == (0, 5)
    s.peer.mav.mission_set_current_send(1, 1, 2)
    assert [m.seq for m in s.new("MISSION_CURRENT")] == [2]
    s.peer.mav.mission_set_current_send(1, 1, 9)                           # not in the list
    s.step()
    assert s.bank.navs[0].current == 2 and "WPM: WP CURR CMD: Not in list" in [m.text for m in s.peer.of("STATUSTEXT")]
    # clear
    s.peer.mav.mission_clear_all_send(1, 1, 0)
    assert [a.type for a in s.new("MISSION_ACK")] == [M.MAV_MISSION_ACCEPTED]
    assert s.download()[0] == 0 and s.bank.navs[0].items == []


def test_fence_and_rally_upload_and_download():
    s = Session()
    square = [(-10.0, -10.0), (10.0, -10.0), (10.0, 10.0), (-10.0, 10.0)]
    fence = [item(k, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, en, 0.0, params=(4, 0, 0, 0), mission_type=1)
             for k, en in enumerate(square)]
    fence.append(item(4, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, (3.0, 3.0), 0.0, params=(2.0, 0, 0, 0), mission_type=1))
    assert s.upload(fence, mission_type=1) == [M.MAV_MISSION_ACCEPTED]
    f = s.bank.navs[0].fence
    assert isinstance(f.areas[0], FencePolygon) and f.areas[0].inclusion and len(f.areas[0].vertices_m) == 4
    assert f.areas[0].vertices_m[2] == pytest.approx((10.0, 10.0), abs=0.02)
    assert isinstance(f.areas[1], FenceCircle) and not f.areas[1].inclusion and f.areas[1].radius_m == 2.0
    assert f.inside(0.0, 0.0) and not f.inside(3.5, 3.0) and not f.inside(11.0, 0.0)
    assert s.download(1)[0] == 5 and s.bank.navs[0].items == []            # the mission is untouched
    rally = [item(0, M.MAV_CMD_NAV_RALLY_POINT, (20.0, 5.0), 2.0, params=(0, 0, 0, 0), mission_type=2)]
    assert s.upload(rally, mission_type=2) == [M.MAV_MISSION_ACCEPTED]
    assert s.bank.navs[0].rally == [pytest.approx((20.0, 5.0, 2.0), abs=0.02)]
    s.peer.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_ALL)
    assert [(a.type, a.mission_type) for a in s.new("MISSION_ACK")] == [(0, M.MAV_MISSION_TYPE_ALL)]
    assert s.bank.navs[0].fence.areas == () and s.bank.navs[0].rally == []


@pytest.mark.parametrize("bad, result", [
    (dict(frame=M.MAV_FRAME_LOCAL_NED), M.MAV_MISSION_UNSUPPORTED_FRAME),
    (dict(frame=M.MAV_FRAME_BODY_FRD), M.MAV_MISSION_UNSUPPORTED_FRAME),
    (dict(cmd=M.MAV_CMD_DO_JUMP, frame=M.MAV_FRAME_MISSION), M.MAV_MISSION_UNSUPPORTED),
    (dict(cmd=31000), M.MAV_MISSION_UNSUPPORTED),
    (dict(cmd=M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION), M.MAV_MISSION_ERROR),     # a fence item in a mission
    (dict(xy=(910000000, 85455940)), M.MAV_MISSION_INVALID_PARAM5_X),         # latitude 91 deg
    (dict(xy=(473977420, -1810000000)), M.MAV_MISSION_INVALID_PARAM6_Y),      # longitude -181 deg
    (dict(xy=(483977420, 85455940)), M.MAV_MISSION_INVALID_PARAM5_X),         # 111 km north of home
    (dict(xy=(473977420, 103000000)), M.MAV_MISSION_INVALID_PARAM6_Y),        # 130 km east
    (dict(z=math.nan), M.MAV_MISSION_INVALID_PARAM7),
    (dict(z=1e6), M.MAV_MISSION_INVALID_PARAM7),
    (dict(params=(math.inf, 0.5, 0.0, 0.0)), M.MAV_MISSION_INVALID_PARAM1),
    (dict(params=(0.0, 0.5, 0.0, -math.inf)), M.MAV_MISSION_INVALID_PARAM4),
])
def test_bad_items_are_refused_with_px4_codes_and_the_old_mission_stays(bad, result):
    s = Session()
    good = [item(0, en=(1.0, 1.0)), item(1, en=(2.0, 2.0))]
    assert s.upload(good) == [M.MAV_MISSION_ACCEPTED]
    mission = [item(0, en=(5.0, 0.0)), item(1, **bad), item(2, en=(6.0, 0.0))]
    assert s.upload(mission) == [result]
    assert [it.pos_m[:2] for it in s.bank.navs[0].items] == [pytest.approx((1.0, 1.0), abs=0.02),
                                                            pytest.approx((2.0, 2.0), abs=0.02)]
    assert s.upload(mission[:1]) == [M.MAV_MISSION_ACCEPTED]               # next transfer works
    assert s.ep.stats.handler_errors == 0


@pytest.mark.parametrize("mission_type", [0, 1, 2])
def test_too_many_items_no_space(mission_type):
    s = Session()
    limit = MAX_ITEMS[mission_type]
    assert limit == {0: 500, 1: 64, 2: 32}[mission_type]
    s.peer.mav.mission_count_send(1, 1, limit + 1, mission_type)
    acks = s.new("MISSION_ACK")
    assert [(a.type, a.mission_type) for a in acks] == [(M.MAV_MISSION_NO_SPACE, mission_type)]
    assert s.peer.of("MISSION_REQUEST_INT") == []
    s.peer.mav.mission_count_send(1, 1, 65535, mission_type)
    assert [a.type for a in s.new("MISSION_ACK")] == [M.MAV_MISSION_NO_SPACE]
    s.peer.mav.mission_count_send(1, 1, 3, 7)                              # no such mission type
    assert [a.type for a in s.new("MISSION_ACK")] == [M.MAV_MISSION_INVALID]


def test_bad_fences_are_refused():
    s = Session()
    two = [item(k, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, (k, 0.0), 0, params=(2, 0, 0, 0), mission_type=1)
           for k in range(2)]
    assert s.upload(two, mission_type=1) == [M.MAV_MISSION_ERROR]          # PX4: too few vertices
    short = [item(k, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, (k, k * k), 0, params=(4, 0, 0, 0), mission_type=1)
             for k in range(3)]
    assert s.upload(short, mission_type=1) == [M.MAV_MISSION_ERROR]        # says 4 vertices, has 3
    circle = [item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, (0, 0), 0, params=(-5.0, 0, 0, 0), mission_type=1)]
    assert s.upload(circle, mission_type=1) == [M.MAV_MISSION_INVALID_PARAM1]
    wp = [item(0, mission_type=1)]
    assert s.upload(wp, mission_type=1) == [M.MAV_MISSION_UNSUPPORTED]     # a waypoint in a fence
    assert s.bank.navs[0].fence is None


def test_sequence_errors_retries_and_timeout():
    s = Session()
    peer = s.peer
    peer.mav.mission_count_send(1, 1, 2, 0)
    s.step()
    assert [m.seq for m in peer.of("MISSION_REQUEST_INT")] == [0]
    peer.mav.mission_item_int_send(*item(1, en=(3.0, 0.0)))               # out of order: ignored
    s.step(0.3)                                                            # > 0.25 s: asked again
    assert [m.seq for m in peer.of("MISSION_REQUEST_INT")] == [0, 0] and peer.of("MISSION_ACK") == []
    peer.mav.mission_count_send(1, 1, 2, 0)                                # COUNT again before item 0: re-request
    s.step()
    assert [m.seq for m in peer.of("MISSION_REQUEST_INT")][-1] == 0
    peer.mav.mission_item_int_send(*item(0, en=(3.0, 0.0)))
    s.step()
    assert [m.seq for m in peer.of("MISSION_REQUEST_INT")][-1] == 1
    peer.mav.mission_count_send(1, 1, 2, 0)                                # busy now: error
    assert [a.type for a in s.new("MISSION_ACK")] == [M.MAV_MISSION_ERROR]
    s.step(5.2)                                                            # the client went silent
    assert "Operation timeout" in [m.text for m in peer.of("STATUSTEXT")]
    peer.mav.mission_item_int_send(*item(5, en=(3.0, 0.0)))                # no transfer now
    assert [a.type for a in s.new("MISSION_ACK")] == [M.MAV_MISSION_ERROR]
    # download: a request out of order aborts it with MAV_MISSION_ERROR
    assert s.upload([item(0), item(1), item(2)]) == [M.MAV_MISSION_ACCEPTED]
    peer.mav.mission_item_int_send(*item(2))                               # the last item again: ACK again
    assert [a.type for a in s.new("MISSION_ACK")] == [M.MAV_MISSION_ACCEPTED]
    peer.mav.mission_request_list_send(1, 1, 0)
    s.step()
    peer.mav.mission_request_int_send(1, 1, 2, 0)
    assert [a.type for a in s.new("MISSION_ACK")] == [M.MAV_MISSION_ERROR]
    assert s.download()[0] == 3                                            # and a new download works
    # the vehicle is unharmed: heartbeats and commands go on
    n = len(peer.of("HEARTBEAT"))
    s.step(1.1)
    assert len(peer.of("HEARTBEAT")) > n and s.ep.stats.handler_errors == 0


def test_mission_messages_for_others_are_ignored_and_uploads_obey_the_command_sources():
    s = Session(command_sources=[(1, 1)])
    s.peer.mav.mission_count_send(1, 1, 1, 0)
    s.step()
    assert s.peer.of("MISSION_REQUEST_INT") == [] and s.ep.stats.foreign_refused == 1
    s.peer.mav.mission_request_list_send(1, 1, 0)                          # reads stay open
    assert [m.count for m in s.new("MISSION_COUNT")] == [0]
    s.peer.mav.mission_request_list_send(7, 1, 0)                          # another system
    assert s.new("MISSION_COUNT") == [] and s.ep.stats.ignored_other_target == 1



def test_random_field_values_in_every_mission_message_never_raise():
    """Valid frames of every mission message with NaN/inf/extreme/random fields (the fuzz test's
    generator): no handler raises, the vehicle keeps streaming, and a good upload works after."""
    from test_mavlink_fuzz import _random_value
    import numpy as np
    s = Session()
    rng = np.random.default_rng(16)
    names = ["MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
             "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT"]
    classes = [M.mavlink_map[getattr(M, f"MAVLINK_MSG_ID_{n}")] for n in names]
    for k in range(900):
        cls = classes[k % len(classes)]
        fields = []
        for fname, ftype in zip(cls.fieldnames, cls.fieldtypes):
            v = _random_value(rng, ftype)
            if fname in ("target_system", "target_component") and rng.random() < 0.8:
                v = 1
            if fname == "mission_type" and rng.random() < 0.8:
                v = int(rng.integers(0, 3))
            if fname in ("seq", "count") and rng.random() < 0.6:
                v = int(rng.integers(0, 4))
            if fname == "frame" and rng.random() < 0.6:
                v = int(rng.choice([0, 2, 3, 5, 6]))
            fields.append(v)
        s.peer.mav.send(cls(*fields))
        if k % 9 == 8:
            s.step(0.01)
    s.step(6.0)                                                            # any transfer left times out
    assert s.ep.stats.handler_errors == 0, s.ep.stats.last_error
    assert s.upload([item(0, en=(1.0, 2.0)), item(1, en=(3.0, 4.0))]) == [M.MAV_MISSION_ACCEPTED]
    assert s.bank.navs[0].items[1].pos_m == pytest.approx((3.0, 4.0, 5.0), abs=0.02)
    n = len(s.peer.of("HEARTBEAT"))
    s.step(1.1)
    assert len(s.peer.of("HEARTBEAT")) > n


def test_float_items_and_legacy_requests():
    """MISSION_ITEM (float degrees) answers work; a client that refuses MISSION_REQUEST_INT with
    MAV_MISSION_UNSUPPORTED gets MISSION_REQUEST; MISSION_REQUEST downloads get MISSION_ITEM; the
    next upload starts with MISSION_REQUEST_INT again."""
    s = Session()
    lat, lon = (v * 1e-7 for v in geo(6.0, -2.0))
    s.peer.mav.mission_count_send(1, 1, 1, 0)
    s.step()
    s.peer.mav.mission_ack_send(1, 1, M.MAV_MISSION_UNSUPPORTED, 0)
    assert [m.seq for m in s.new("MISSION_REQUEST")] == [0]
    s.peer.mav.mission_item_send(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 16, 0, 1, 0, 0.5, 0, 0, lat, lon, 4.0, 0)
    assert [a.type for a in s.new("MISSION_ACK")] == [M.MAV_MISSION_ACCEPTED]
    assert s.bank.navs[0].items[0].pos_m == pytest.approx((6.0, -2.0, 4.0), abs=0.5)   # float32 degrees: ~0.3 m
    s.peer.mav.mission_request_list_send(1, 1, 0)
    s.step()
    s.peer.mav.mission_request_send(1, 1, 0, 0)
    got = s.new("MISSION_ITEM")
    assert len(got) == 1 and got[0].x == pytest.approx(lat, abs=1e-6) and got[0].frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    s.peer.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, 0)
    assert s.upload([item(0, en=(1.0, 1.0))]) == [M.MAV_MISSION_ACCEPTED]


def test_int_items_in_the_plain_global_frames_are_read_as_1e7_degrees():
    """MAVSDK sends MISSION_ITEM_INT with MAV_FRAME_GLOBAL_RELATIVE_ALT (3): PX4 reads x, y as
    1e-7 deg whenever the message is the INT one; so does this vehicle, and returns them so."""
    s = Session()
    items = [item(0, en=(7.0, -3.0), z=2.0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT),
             item(1, en=(1.0, 2.0), z=HOME.alt_m + 4.0, frame=M.MAV_FRAME_GLOBAL)]
    assert s.upload(items) == [M.MAV_MISSION_ACCEPTED]
    assert s.bank.navs[0].items[0].pos_m == pytest.approx((7.0, -3.0, 2.0), abs=0.02)
    assert s.bank.navs[0].items[1].pos_m == pytest.approx((1.0, 2.0, 4.0), abs=0.02)   # AMSL -> above home
    _, down = s.download()
    assert [(d.frame, d.x, d.y) for d in down] == [(it[3], it[11], it[12]) for it in items]


def test_do_set_mission_current_command():
    s = Session()
    assert s.upload([item(0), item(1, en=(2.0, 0.0)), item(2, en=(4.0, 0.0))]) == [M.MAV_MISSION_ACCEPTED]
    for seq in (2, -1, 3, math.nan):
        s.peer.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, seq)
    s.step()
    assert [a.result for a in s.peer.of("COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_ACCEPTED,
                                                             M.MAV_RESULT_DENIED, M.MAV_RESULT_DENIED]
    assert s.bank.navs[0].current == 2 and s.peer.of("MISSION_CURRENT")[-1].seq == 2
