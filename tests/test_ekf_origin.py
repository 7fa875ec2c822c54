"""controller.ekf_origin: the INIT phase learns the autopilot's EKF origin (GPS_GLOBAL_ORIGIN),
refuses to arm while it is off the mission home (check), sets it first (set); the model endpoint
answers the request and SET_GPS_GLOBAL_ORIGIN as PX4 does; the pymavlink link's wire fields."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.agent import Agent
from flightstack.link.base import PendingCommand
from flightstack.link.pymavlink_link import PymavlinkLink
from flightstack.phases import Phase
from mission.loader import MissionError
from protocol import frames
from protocol.transport import MemoryTransport
from sim.mavlink.endpoint import VehicleEndpoint
from tests.pointmass import make_mission
from tests.test_agent import FakeLink, _stub, run
from tests.test_mavlink_endpoint import HOME, FakeBank, Peer, acks
from tests.test_mavlink_endpoint import run as run_ep


def _home(m):
    return (m.home.lat_deg, m.home.lon_deg, m.home.alt_m)


def _shifted(m, east_m, north_m, up_m=0.0):
    """The geodetic point east/north/up of the mission home (an autopilot booted there)."""
    return tuple(float(v) for v in frames.enu_to_geodetic((east_m, north_m, up_m), *_home(m)))


class OriginLink(FakeLink):
    """FakeLink with PX4's EKF origin: REQUEST_MESSAGE(GPS_GLOBAL_ORIGIN) answers the current
    origin (DENIED while there is none); SET_GPS_GLOBAL_ORIGIN moves it, but like PX4 only after
    the immediate echo (which still shows the old one)."""

    def __init__(self, origin, start=(1.4, 0.0, 0.0)):
        super().__init__(start=start)
        self.origin = origin
        self.pending_origin = None
        self.requests, self.sets = [], []

    def poll(self, now_s):
        super().poll(now_s)
        if self.pending_origin is not None:        # EKF2 handles the command after the echo went out
            self.origin, self.pending_origin = self.pending_origin, None

    def request_ekf_origin(self, now_s):
        self.requests.append(now_s)
        if self.origin is None:
            return self._ack(now_s, "request_ekf_origin", ok=False)
        self.telemetry.ekf_origin_geodetic, self.telemetry.ekf_origin_rx_t_s = self.origin, now_s
        return self._ack(now_s, "request_ekf_origin")

    def set_ekf_origin(self, now_s, lat_deg, lon_deg, alt_m):
        self.sets.append((now_s, lat_deg, lon_deg, alt_m))
        if self.origin is not None:
            self.telemetry.ekf_origin_geodetic = self.origin       # the echo: the old origin
        self.pending_origin = (lat_deg, lon_deg, alt_m)
        return True


def _agent(mode, origin, **ctrl):
    m = make_mission(n=4, controller={"transport_start_s": 10.0, "ekf_origin": mode, **ctrl})
    o = origin(m) if callable(origin) else origin
    link = OriginLink(o)
    return m, link, Agent(m, 1, link, perception=_stub(m))


def _arms(link):
    return [t for t, c in link.commands if c == "arm"]


def test_check_refuses_to_arm_with_a_wrong_origin_and_says_why():
    m, link, a = _agent("check", lambda m: _shifted(m, 12.0, -5.0))
    run(a, link, 0.0, 5.0)
    assert a.phase == Phase.INIT and _arms(link) == [] and not link.armed
    assert a.status.ekf_origin_offset_m == pytest.approx(13.0, abs=1e-3)
    texts = [t for _, t in a.status.events]
    origin_texts = [t for t in texts if "EKF origin" in t]     # one event per state, not one per tick
    assert len(origin_texts) == 2 and "EKF origin unknown (asked GPS_GLOBAL_ORIGIN)" in origin_texts[0]
    assert "13.000 m from the mission home (tolerance 0.05 m): not arming" in origin_texts[1]
    assert link.sets == []                                          # check never sets
    assert 4 <= len(link.requests) <= 6                             # asked again every ORIGIN_RETRY_S (1 s)


def test_check_arms_when_the_origin_is_the_home():
    m, link, a = _agent("check", lambda m: _shifted(m, 0.02, 0.0, 0.01))
    run(a, link, 0.0, 1.0)
    assert a.phase in (Phase.ARMING, Phase.TAKEOFF) and len(_arms(link)) == 1
    assert a.status.ekf_origin_offset_m == pytest.approx(math.hypot(0.02, 0.01), abs=1e-4)
    assert any("m from the mission home: ok" in t for _, t in a.status.events)


def test_check_waits_while_the_autopilot_has_no_origin():
    m, link, a = _agent("check", None)
    run(a, link, 0.0, 3.0)
    assert a.phase == Phase.INIT and _arms(link) == []
    assert math.isnan(a.status.ekf_origin_offset_m)
    assert any("EKF origin unknown" in t for _, t in a.status.events)


def test_set_sends_the_home_and_arms_after_the_echo_matches():
    m, link, a = _agent("set", lambda m: _shifted(m, -30.0, 8.0, 1.5))
    run(a, link, 0.0, 4.0)
    home = _home(m)
    assert link.sets and link.sets[0][1:] == home
    assert link.origin == home
    # the echo of the first set still showed the old origin: set and asked again at the retry
    # (1 s on), whose answer matches: armed then, no more sets
    first_arm = _arms(link)[0]
    assert 1.0 <= first_arm < 1.1 and [s[0] for s in link.sets] == [0.0, 1.0]
    assert a.phase != Phase.INIT and link.armed
    assert a.status.ekf_origin_offset_m < 1e-6
    texts = [t for _, t in a.status.events]
    assert any("setting it to the home (SET_GPS_GLOBAL_ORIGIN)" in t for t in texts)


def test_off_asks_nothing_and_arms_at_once():
    m, link, a = _agent("off", lambda m: _shifted(m, 50.0, 0.0))
    run(a, link, 0.0, 0.5)
    assert link.requests == [] and link.sets == [] and len(_arms(link)) == 1
    assert not any("EKF origin" in t for _, t in a.status.events)


def test_a_link_without_origin_support_refuses_with_a_clear_event():
    m = make_mission(n=4, controller={"transport_start_s": 10.0, "ekf_origin": "check"})
    link = FakeLink(start=(1.4, 0.0, 0.0))          # the AutopilotLink defaults: cannot request
    a = Agent(m, 1, link, perception=_stub(m))
    run(a, link, 0.0, 2.0)
    assert a.phase == Phase.INIT and _arms(link) == []
    assert any("FakeLink cannot request GPS_GLOBAL_ORIGIN" in t for _, t in a.status.events)


def test_a_lost_request_is_asked_again_and_the_stack_then_arms():
    m, link, a = _agent("check", lambda m: _home(m))
    answer = link.request_ekf_origin
    lost = []

    def first_lost(now_s):
        if not lost:                                  # the link gave up on the first one (no final ack)
            lost.append(now_s)
            return PendingCommand(name="request_ekf_origin", sent_t_s=now_s, done=True, timed_out=True,
                                  error="no final COMMAND_ACK after 4 transmission(s)")
        return answer(now_s)
    link.request_ekf_origin = first_lost
    run(a, link, 0.0, 2.0)
    assert lost == [0.0] and len(_arms(link)) == 1 and 1.0 <= _arms(link)[0] < 1.1
    texts = [t for _, t in a.status.events if "EKF origin" in t]
    assert texts[1] == "EKF origin unknown (no final COMMAND_ACK after 4 transmission(s)): not arming"
    assert texts[-1] == "EKF origin 0.000 m from the mission home: ok"


def test_set_on_a_link_that_cannot_send_it_refuses_once_and_for_good():
    m = make_mission(n=4, controller={"transport_start_s": 10.0, "ekf_origin": "set"})
    link = FakeLink(start=(1.4, 0.0, 0.0))
    a = Agent(m, 1, link, perception=_stub(m))
    run(a, link, 0.0, 3.0)
    texts = [t for _, t in a.status.events if "EKF origin" in t or "SET_GPS" in t]
    assert a.phase == Phase.INIT and _arms(link) == []
    assert texts[-1] == "FakeLink cannot send SET_GPS_GLOBAL_ORIGIN: not arming (controller.ekf_origin set)"
    assert len(texts) <= 2                              # no event per retry


def test_bad_ekf_origin_values_are_refused_naming_the_field():
    with pytest.raises((MissionError, ValueError)) as e:
        make_mission(controller={"ekf_origin": "sometimes"})
    assert "ekf_origin" in str(e.value)
    with pytest.raises((MissionError, ValueError)) as e:
        make_mission(controller={"ekf_origin_tolerance_m": 0.005})       # below what 1e-7 deg can carry
    assert "ekf_origin_tolerance_m" in str(e.value)


def test_an_unquoted_off_in_yaml_is_the_word_off(tmp_path):
    """YAML 1.1 reads `ekf_origin: off` as false; the mission means the choice 'off' (also a GNSS
    glitch's `failure: off`)."""
    import yaml
    from mission.loader import load_mission
    from tests.test_mission_loading import MISSION_DIR
    d = yaml.safe_load((MISSION_DIR / "hover_short.yaml").read_text())
    d.setdefault("controller", {})["ekf_origin"] = False
    d["events"] = [{"type": "gnss_glitch", "t_s": 5.0, "robot": 1, "duration_s": 1.0, "failure": False}]
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(d).replace("false", "off"))
    assert "ekf_origin: off" in path.read_text() and "failure: off" in path.read_text()
    m = load_mission(path)
    assert m.controller.ekf_origin == "off" and m.events[0].failure == "off"
    d["controller"]["ekf_origin"] = True                                  # `on` is not a choice
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(MissionError, match="ekf_origin"):
        load_mission(path)


# --- the model endpoint and the pymavlink link ---------------------------------------------

def _endpoint():
    bank = FakeBank(1)
    veh, peer_end = MemoryTransport.pair()
    ep = VehicleEndpoint(0, bank, veh, HOME)
    return bank, ep, peer_end


def test_model_answers_request_message_with_the_home_in_1e7_deg_and_mm():
    bank, ep, end = _endpoint()
    peer = Peer(end)
    peer.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
    run_ep(ep, peer, 0.0, 0.02)
    (o,) = peer.of("GPS_GLOBAL_ORIGIN")
    assert (o.latitude, o.longitude, o.altitude) == (473977420, 85455940, 488000)
    assert acks(peer, M.MAV_CMD_REQUEST_MESSAGE) == [(M.MAV_RESULT_ACCEPTED, 0)]
    bank.estimate_valid = False                      # PX4 before EKF2 has an origin: DENIED, nothing sent
    peer.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
    run_ep(ep, peer, 0.02, 0.02)
    assert len(peer.of("GPS_GLOBAL_ORIGIN")) == 1
    assert acks(peer, M.MAV_CMD_REQUEST_MESSAGE)[-1] == (M.MAV_RESULT_DENIED, 0)


def test_model_obeys_set_gps_global_origin_for_its_own_id_only_and_answers_every_one():
    """PX4 v1.12 applies SET_GPS_GLOBAL_ORIGIN only for its own system id and answers each with
    its GPS_GLOBAL_ORIGIN (the answer is outside the target check)."""
    bank, ep, end = _endpoint()
    peer = Peer(end)
    peer.mav.set_gps_global_origin_send(1, 473977420, 85455940, 488000)
    peer.mav.set_gps_global_origin_send(0, 474000000, 85500000, 500000)       # PX4: not applied for target 0
    peer.mav.set_gps_global_origin_send(1, 474000000, 85500000, 500000)       # another origin: echo the home
    run_ep(ep, peer, 0.0, 0.02)
    echoes = [(o.latitude, o.longitude, o.altitude) for o in peer.of("GPS_GLOBAL_ORIGIN")]
    assert echoes == [(473977420, 85455940, 488000)] * 3
    assert ep.stats.origin_sets_ignored == 1 and ep.stats.ignored_other_target == 1
    assert peer.of("COMMAND_ACK") == []              # a message, not a command: no ack


def test_pymavlink_link_requests_and_sets_the_origin_on_the_wire():
    bank, ep, end = _endpoint()
    link = PymavlinkLink(end, 1, timesync_period_s=0)
    t = 0.0
    for _ in range(5):
        ep.update(t)
        link.poll(t)
        t += 0.004
    assert link.telemetry.ekf_origin_geodetic is None           # never streamed unasked
    pc = link.request_ekf_origin(t)
    assert link.set_ekf_origin(t, 47.4, 8.55, 490.25)
    for _ in range(5):
        ep.update(t)
        link.poll(t)
        t += 0.004
    assert pc.ok
    lat, lon, alt = link.telemetry.ekf_origin_geodetic
    assert abs(lat - HOME.lat_deg) < 1e-7 and abs(lon - HOME.lon_deg) < 1e-7 and abs(alt - HOME.alt_m) < 1e-3
    assert ep.stats.origin_sets_ignored == 1                    # 47.4, 8.55, 490.25 reached the model


def test_agent_with_set_on_the_model_endpoint_arms_after_the_home_comes_back():
    """The whole path over MAVLink bytes: agent (ekf_origin set) -> PymavlinkLink -> the model's
    VehicleEndpoint, which answers with the mission home: the stack arms after one exchange."""
    m = make_mission(n=4, controller={"transport_start_s": 10.0, "ekf_origin": "set"})
    bank = FakeBank(1)
    veh, end = MemoryTransport.pair()
    ep = VehicleEndpoint(0, bank, veh, m.home)
    link = PymavlinkLink(end, 1, timesync_period_s=0)
    a = Agent(m, 1, link, perception=_stub(m))
    t = 0.0
    while t < 1.0 and a.phase == Phase.INIT:
        ep.update(t)
        a.step(t)
        t = round(t + 0.02, 6)
    assert a.phase == Phase.ARMING and t < 0.2
    assert a.status.ekf_origin_offset_m < 1e-3 and a._origin.sets_sent == 1
    assert ep.stats.origin_sets_ignored == 0                     # the stack sent exactly the model's home


def test_agent_refuses_a_mavsdk_link_when_the_mission_checks_the_origin(tmp_path, capsys):
    """MavsdkLink cannot read GPS_GLOBAL_ORIGIN: `swarmlift agent` says so at start (exit 2)
    instead of waiting in INIT for an origin that never comes."""
    import yaml
    from swarmlift.cli import main
    from tests.test_mission_loading import MISSION_DIR
    d = yaml.safe_load((MISSION_DIR / "hover_short.yaml").read_text())
    d.setdefault("controller", {})["ekf_origin"] = "set"
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(d))
    rc = main(["agent", "--mission", str(path), "--robot", "1", "--connect", "mavsdk+udpin://0.0.0.0:14540"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "the MAVSDK link cannot read the EKF origin that controller.ekf_origin set needs" in err[0]
