"""The same raw mission-protocol client against real PX4 (SWARMLIFT_PX4, lockstep on swarmlift's
world; skipped without it) and against the simulated vehicle: the answers must match.

3-waypoint MISSION_ITEM_INT upload -> download -> circle-inclusion fence upload -> an item in a
local frame (refused) -> the mission still there -> MISSION_CLEAR_ALL (all types) -> nothing left.
No flight: the vehicles sit on the ground, disarmed.
"""
from __future__ import annotations

import math

import pytest
from pymavlink import mavutil

from protocol.frames import enu_to_geodetic
from tests.test_px4_support import (
    Px4Client,
    free_robot_mission,
    px4_runtime_or_skip,
    run_until,
)

M = mavutil.mavlink
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MISSION, FENCE, ALL = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_ALL
pytestmark = pytest.mark.timeout(300)


def _items(home):
    """(seq, frame, command, current, autocontinue, p1..p4, x, y, z, mission_type) tuples."""
    def wp(seq, e, n, up):
        lat, lon, _ = enu_to_geodetic((e, n, 0.0), home.lat_deg, home.lon_deg, home.alt_m)
        return (seq, REL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.5, 0.0, math.nan,
                round(lat * 1e7), round(lon * 1e7), float(up), MISSION)
    return [wp(0, 0.0, 0.0, 3.0), wp(1, 10.0, 0.0, 3.0), wp(2, 10.0, -20.0, 4.5)]


def _fence(home):
    lat, lon = round(home.lat_deg * 1e7), round(home.lon_deg * 1e7)
    return [(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0, 1, 60.0, 0.0, 0.0, 0.0,
             lat, lon, 0.0, FENCE)]


def _fields(msg):
    return (msg.seq, msg.frame, msg.command, msg.autocontinue, msg.param1, msg.param2, msg.param3,
            msg.param4, msg.x, msg.y, msg.z, msg.mission_type)


def _same(a, b) -> bool:
    return len(a) == len(b) and all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
                                    for x, y in zip(a, b))


def _sequence(mav, target, run, msgs, home):
    """mav: pymavlink sender; run(seconds, until) -> bool; msgs: the list every received MISSION_*
    message is appended to. Returns what the vehicle answered."""
    def wait(kinds, s=3.0, pred=lambda m: True):
        """The first new message of one of `kinds` satisfying pred (None after s seconds)."""
        n = len(msgs)

        def first():
            return next((m for m in msgs[n:] if m.get_type() in kinds and pred(m)), None)
        run(s, lambda: first() is not None)
        return first()

    def upload(items, mission_type):
        mav.mission_count_send(target, 1, len(items), mission_type)
        asked = []
        for _ in range(3 * len(items) + 2):
            m = wait(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"))
            if m is None:
                return asked, None
            if m.get_type() == "MISSION_ACK":
                return asked, (m.type, m.mission_type)
            asked.append((m.get_type(), m.seq))
            it = items[m.seq]
            mav.mission_item_int_send(target, 1, it[0], it[1], it[2], it[3], it[4], *it[5:9],
                                      it[9], it[10], it[11], it[12])
        return asked, "no ack"

    def download(mission_type):
        mav.mission_request_list_send(target, 1, mission_type)
        c = wait(("MISSION_COUNT",))
        if c is None:
            return None, []
        got = []
        for seq in range(c.count):
            mav.mission_request_int_send(target, 1, seq, mission_type)
            m = wait(("MISSION_ITEM_INT",), pred=lambda m, seq=seq: m.seq == seq)
            got.append(_fields(m) if m is not None else None)
        mav.mission_ack_send(target, 1, M.MAV_MISSION_ACCEPTED, mission_type)
        run(0.2)
        return c.count, got

    out = {}
    items = _items(home)
    out["upload"] = upload(items, MISSION)
    out["download"] = download(MISSION)
    out["items_equal"] = [_same(g, (it[0], *it[1:3], *it[4:])) if g else False
                          for g, it in zip(out["download"][1], items)]
    out["fence_upload"] = upload(_fence(home), FENCE)
    out["fence_download"] = download(FENCE)
    bad = [(0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.5, 0.0, math.nan, 5, 5, -3.0, MISSION)]
    out["bad_frame"] = upload(bad, MISSION)
    out["after_bad_count"] = download(MISSION)[0]
    mav.mission_clear_all_send(target, 1, ALL)
    ack = wait(("MISSION_ACK",))
    out["clear_all"] = (ack.type, ack.mission_type) if ack is not None else None
    out["after_clear_count"] = (download(MISSION)[0], download(FENCE)[0])
    return out


def _run_px4(rt):
    from sim.px4.session import Px4Sim
    mission = free_robot_mission(duration_s=120.0)
    with Px4Sim(mission, seed=3, px4=rt.root) as sim:
        c = Px4Client(sim.offboard_ports[0], mavlink2=True)
        try:
            assert run_until(sim, c, lambda: "HOME_POSITION" in c.last, 30.0)

            def run(s, until=None):
                return run_until(sim, c, until or (lambda: False), s)
            out = _sequence(c.conn.mav, c.target, run, c.mission_msgs, mission.home)
            out["texts"] = list(c.texts)
            return out
        finally:
            c.close()


def _run_sim():
    from guided_rig import Rig
    r = Rig()
    r.run(1.0)
    return _sequence(r.tx, 1, lambda s, until=None: r.run(s, until=until), r.mission_msgs, r.home)


def _check_own_answers(out):
    assert out["upload"] == ([("MISSION_REQUEST_INT", 0), ("MISSION_REQUEST_INT", 1), ("MISSION_REQUEST_INT", 2)],
                             (M.MAV_MISSION_ACCEPTED, MISSION)), out["upload"]
    assert out["download"][0] == 3 and out["items_equal"] == [True, True, True], out["download"]
    assert out["fence_upload"] == ([("MISSION_REQUEST_INT", 0)], (M.MAV_MISSION_ACCEPTED, FENCE)), out["fence_upload"]
    assert out["fence_download"][0] == 1
    assert out["bad_frame"][1][0] == M.MAV_MISSION_UNSUPPORTED_FRAME, out["bad_frame"]
    assert out["after_bad_count"] == 3
    assert out["clear_all"] == (M.MAV_MISSION_ACCEPTED, ALL)
    assert out["after_clear_count"] == (0, 0)


def test_simulated_mission_answers():
    """The simulated side alone (runs without PX4): the answers the comparison expects."""
    _check_own_answers(_run_sim())


def test_mission_answers_match_real_px4():
    rt = px4_runtime_or_skip()
    px4 = _run_px4(rt)
    ours = _run_sim()
    for key in ("fence_upload", "bad_frame", "after_bad_count", "clear_all", "after_clear_count", "items_equal"):
        assert ours[key] == px4[key], (key, ours[key], px4[key])
    assert ours["download"][0] == px4["download"][0] == 3
    assert all(_same(a, b) for a, b in zip(ours["download"][1], px4["download"][1])), (ours["download"], px4["download"])
    # Documented differences (docs/MAVLINK.md) with the bundled 1.12-era PX4:
    # 1. its first request of its first upload is MISSION_REQUEST (float), as it learns the client's
    #    int mode only from the first MISSION_ITEM_INT; the sequence and the ack are the same
    assert [q[1] for q in px4["upload"][0]] == [q[1] for q in ours["upload"][0]] == [0, 1, 2]
    assert px4["upload"][1] == ours["upload"][1] == (M.MAV_MISSION_ACCEPTED, MISSION)
    assert [q[0] for q in px4["upload"][0]] == ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_REQUEST_INT"]
    # 2. its downloaded fence item has autocontinue 0 and mission_type 0; ours comes back as uploaded
    (pc, [pf]), (oc, [of]) = px4["fence_download"], ours["fence_download"]
    assert pc == oc == 1 and pf[:3] + pf[4:11] == of[:3] + of[4:11], (pf, of)
    assert (pf[3], pf[11]) == (0, MISSION) and (of[3], of[11]) == (1, FENCE), (pf, of)
    _check_own_answers({**px4, "upload": ours["upload"]})
