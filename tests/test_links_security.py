"""The companion's side of link security (issue 18): PymavlinkLink with a key verifies what the
vehicle signs, and a frame without the key cannot lock it out of the vehicle's telemetry and
acks; it reports other sources it sees commanding its autopilot (`foreign_sources`)."""
from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M

from link_fakes import SYSID, _exchange, _pair
from protocol.signing import (KEY_ENV, exposure_warning, key_id, load_key, open_to_network, parse_key)
from protocol.transport import MemoryTransport
from flightstack.link import open_link

KEY = bytes(range(1, 33))
WRONG_KEY = bytes(range(101, 133))


def _forged(mav_ts: int, msg) -> bytes:
    """`msg` on the vehicle's signing stream (its ids, link 0) at timestamp `mav_ts`, signed with
    a wrong key."""
    forger = M.MAVLink(None, SYSID, 1)
    forger.signing.secret_key, forger.signing.sign_outgoing, forger.signing.timestamp = WRONG_KEY, True, mav_ts
    return msg.pack(forger)


def test_forged_vehicle_frame_does_not_lock_the_companion_out():
    px4, link = _pair(signing_key=KEY, signing_timestamp=10, px4_key=KEY)
    px4.heartbeat()
    _exchange(px4, link, 0.0)
    assert link.connected
    vehicle_end = px4.transport
    vehicle_end.write(_forged(2 ** 48 - 1, M.MAVLink_local_position_ned_message(0, 9.0, 9.0, -9.0, 0, 0, 0)))
    link.poll(0.1)
    assert link.mav.signing.badsig_count == 1 and link.telemetry.position_m[0] != link.telemetry.position_m[0]
    px4.mav.local_position_ned_send(0, 1.0, 2.0, -3.0, 0, 0, 0)      # the real vehicle, later timestamp
    link.poll(0.2)
    assert link.telemetry.position_m.tolist() == [2.0, 1.0, 3.0]     # NED -> ENU
    cmd = link.command_arm(0.3)
    _exchange(px4, link, 0.3)
    assert cmd.ok and px4.mav.signing.goodsig_count >= 1


def test_companion_refuses_unsigned_and_wrong_key_telemetry():
    for px4_key in (None, WRONG_KEY):
        px4, link = _pair(signing_key=KEY, signing_timestamp=10, px4_key=px4_key)
        px4.heartbeat()
        px4.mav.local_position_ned_send(0, 1.0, 2.0, -3.0, 0, 0, 0)
        _exchange(px4, link, 0.0)
        assert not link.connected and link.stats["bad_packets"] == 2


def test_companion_reports_other_sources_commanding_its_vehicle():
    px4, link = _pair()
    px4.heartbeat()
    _exchange(px4, link, 0.0)
    assert link.foreign_sources() == []
    px4.mav.command_ack_send(M.MAV_CMD_NAV_LAND, 0, 0, 0, 77, 190)    # the vehicle answered someone else
    other = M.MAVLink(px4.transport, 78, 190)                           # another GCS on this link
    other.command_long_send(SYSID, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    other.command_long_send(SYSID + 1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)  # not ours
    link.poll(1.5)
    got = [(f.sysid, f.compid, f.first_t_s, f.count, f.evidence) for f in link.foreign_sources()]
    assert got == [(77, 190, 1.5, 1, "ack"), (78, 190, 1.5, 1, "command")]


# --- keys ------------------------------------------------------------------------------------
def test_key_from_file_or_environment_never_in_messages(tmp_path):
    hexkey = KEY.hex()
    f = tmp_path / "key"
    f.write_text(hexkey.upper() + "\n")
    assert load_key(str(f)) == KEY
    f.write_bytes(KEY)                                                   # 32 raw bytes
    assert load_key(str(f)) == KEY
    assert load_key(environ={KEY_ENV: hexkey}) == KEY
    assert load_key(environ={}) is None and load_key(environ={KEY_ENV: "  "}) is None
    assert load_key(str(f), environ={KEY_ENV: WRONG_KEY.hex()}) == KEY    # the file wins
    bad = hexkey[:-2] + "zz"
    for call in (lambda: parse_key(bad), lambda: load_key(environ={KEY_ENV: hexkey[:40]}),
                 lambda: (f.write_text(bad), load_key(str(f)))):
        with pytest.raises(ValueError) as err:
            call()
        assert hexkey[:16] not in str(err.value) and "hex" in str(err.value)
    with pytest.raises(ValueError, match="No such file"):
        load_key(str(tmp_path / "missing"))
    assert key_id(KEY) == key_id(bytes(KEY)) != key_id(WRONG_KEY) and len(key_id(KEY)) == 8
    assert key_id(KEY) not in hexkey


def test_exposure_warning_only_off_loopback():
    assert [open_to_network(h) for h in ("127.0.0.1", "localhost", "::1", "0.0.0.0", "", "192.168.1.5")] == \
        [False, False, False, True, True, True]
    assert exposure_warning("127.0.0.1", signed=False) is None
    assert "unsigned" in exposure_warning("0.0.0.0", signed=False)
    assert "signed" in exposure_warning("10.0.0.2", signed=True) and "unsigned" not in exposure_warning("10.0.0.2", True)


def test_link_key_must_be_32_bytes():
    with pytest.raises(ValueError, match="32 bytes"):
        open_link("memory://", SYSID, transport=MemoryTransport.pair()[1], signing_key=b"short")


def test_wall_clock_companion_and_sim_clock_vehicle_meet():
    """The companion's default signing clock is the wall clock, years ahead of the simulated
    vehicle's: the vehicle's first frames are refused as a too-old new stream until it adopts the
    companion's (verified) timestamp; then the link connects and commands are acknowledged."""
    from sim.mavlink.endpoint import VehicleEndpoint
    from test_mavlink_endpoint import HOME as VEHICLE_HOME, FakeBank
    bank = FakeBank()
    veh, comp = MemoryTransport.pair()
    ep = VehicleEndpoint(0, bank, veh, VEHICLE_HOME, signing_key=KEY)
    link = open_link("memory://", 1, transport=comp, signing_key=KEY)
    ep.update(0.0)
    link.poll(0.0)                          # refuses the vehicle's first frames, sends its heartbeat
    assert not link.connected and link.signing.counts.too_old >= 1
    cmd = None
    for k in range(1, 400):                 # the vehicle heartbeats at 1 Hz: connected after 1 s
        ep.update(k * 0.004)
        link.poll(k * 0.004)
        if link.connected and cmd is None:
            cmd = link.command_arm(k * 0.004)
    assert cmd is not None and cmd.ok and bank.armed[0]
    assert ep.signing.counts.bad_signature == 0 and ep.signing.clock >= link.signing.clock - 10 ** 6
