"""Link security of the vehicle endpoint (issue 18): MAVLink 2 signing that a frame without the
key can neither lock out nor replay past, replay state per signing stream shared by all links of a
vehicle, the new-stream window, SETUP_SIGNING only on a trusted link, and the command-source
policy. Every test drives a VehicleEndpoint in lockstep over memory pipes with hand-built frames."""
from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from protocol.transport import MemoryTransport
from sim.mavlink.endpoint import VehicleEndpoint
from sim.mavlink.telemetry import signing_timestamp
from test_mavlink_endpoint import HOME, FakeBank, Peer, acks, run

M = mavlink
KEY = bytes(range(1, 33))
WRONG_KEY = bytes(range(101, 133))
T0 = signing_timestamp(0.0)              # the vehicle's signing clock at t = 0
MINUTE = 60 * 100_000                    # signing timestamps count 10 us


def _signer(key=KEY, sysid=245, compid=190, link_id=0, timestamp=T0 + 1000):
    mav = M.MAVLink(None, sysid, compid)
    mav.signing.secret_key, mav.signing.sign_outgoing = key, True
    mav.signing.link_id, mav.signing.timestamp = link_id, timestamp
    return mav


def _arm(mav, arm=1) -> bytes:
    return mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, arm, 0, 0, 0, 0, 0, 0).pack(mav)


def _vehicle(n_links=1, **kw):
    bank = FakeBank()
    pairs = [MemoryTransport.pair() for _ in range(n_links)]
    ep = VehicleEndpoint(0, bank, [v for v, _ in pairs] if n_links > 1 else pairs[0][0], HOME,
                         gripper=lambda i, r: None, signing_key=KEY, **kw)
    peers = [Peer(p) for _, p in pairs]          # unsigned readers: they see the acks
    for p in peers:
        p.mav.signing.secret_key = KEY           # verify what the vehicle signs
        p.mav.signing.timestamp = 0
    return bank, ep, peers


def _arm_calls(bank) -> int:
    return sum(1 for c in bank.calls if c[0] == "arm")


# --- lock-out: a frame without the key must not move the replay state ------------------------
@pytest.mark.parametrize("forged_ts", [T0 + 1000 + 10 * MINUTE, 2 ** 48 - 1], ids=["future", "max"])
def test_wrong_signature_with_later_timestamp_does_not_lock_out_the_client(forged_ts):
    """A frame on the legitimate client's stream (same system, component, link id) with a later
    timestamp and a wrong signature is refused, and the client's next signed command still works
    (pymavlink 2.4.50 alone records the forged timestamp first: acks stop until it is passed)."""
    bank, ep, (peer,) = _vehicle()
    client = _signer()
    peer.tr.write(_arm(client))
    t = run(ep, peer, 0.0, 0.02)
    assert _arm_calls(bank) == 1
    forger = _signer(key=WRONG_KEY, timestamp=forged_ts)         # the client's ids, not its key
    peer.tr.write(_arm(forger))
    t = run(ep, peer, t, 0.02)
    assert _arm_calls(bank) == 1 and ep.stats.rx_bad_signature == 1
    peer.tr.write(_arm(client, arm=0))
    peer.tr.write(_arm(client))
    run(ep, peer, t, 0.02)
    assert [c[0] for c in bank.calls] == ["arm", "disarm", "arm"]
    assert acks(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == [(0, 0)] * 3


def test_forged_frame_does_not_move_the_new_stream_window():
    """A new stream is accepted when its timestamp is at most one minute behind the vehicle's
    clock; a forged frame with a huge timestamp does not advance that clock (else every later
    new stream would be refused as too old)."""
    bank, ep, (peer,) = _vehicle()
    peer.tr.write(_arm(_signer(key=WRONG_KEY, sysid=9, timestamp=2 ** 48 - 1)))
    t = run(ep, peer, 0.0, 0.02)
    peer.tr.write(_arm(_signer(timestamp=T0 - MINUTE // 2)))     # new stream, 30 s behind: accepted
    t = run(ep, peer, t, 0.02)
    assert _arm_calls(bank) == 1
    peer.tr.write(_arm(_signer(sysid=246, timestamp=T0 - 2 * MINUTE)))   # new stream, 2 min behind
    run(ep, peer, t, 0.02)
    assert _arm_calls(bank) == 1 and ep.stats.rx_bad_signature == 2


# --- replay ----------------------------------------------------------------------------------
def test_signed_command_replayed_on_the_other_link_is_refused():
    """Replay state is per signing stream (system, component, link id in the frame), whichever
    of the vehicle's links (offboard port, ground-station port) it arrives on."""
    bank, ep, (offboard, gcs) = _vehicle(n_links=2)
    frame = _arm(_signer())
    offboard.tr.write(frame)
    t = run(ep, offboard, 0.0, 0.02)
    assert _arm_calls(bank) == 1
    gcs.tr.write(frame)                                           # captured on one link, replayed on the other
    run(ep, gcs, t, 0.02)
    assert _arm_calls(bank) == 1 and ep.stats.rx_bad_signature == 1
    assert acks(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM) == []


def test_same_link_replay_and_older_timestamps_are_refused():
    bank, ep, (peer,) = _vehicle()
    client = _signer()
    first = _arm(client)
    second = _arm(client)
    peer.tr.write(second)                   # the later one first: the earlier one is now old
    t = run(ep, peer, 0.0, 0.02)
    peer.tr.write(first)
    peer.tr.write(second)
    run(ep, peer, t, 0.02)
    assert _arm_calls(bank) == 1 and ep.stats.rx_bad_signature == 2


# --- refusals that already held (kept) -------------------------------------------------------
def _mavlink1_arm() -> bytes:
    from pymavlink.dialects.v10 import common as v1
    mav = v1.MAVLink(None, 245, 190)
    return mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)


def _tampered_arm() -> bytes:
    """A signed disarm turned into an arm: payload byte changed, CRC recomputed (no secret
    needed), signature left as it was."""
    from protocol.wire import x25crc
    buf = bytearray(_arm(_signer(), arm=0))
    plen = buf[1]
    payload = bytearray(buf[10:10 + plen])
    payload[0:4] = bytes(__import__("struct").pack("<f", 1.0))    # param1: 0 -> 1 (arm)
    buf[10:10 + plen] = payload
    crc = x25crc(bytes(buf[1:10 + plen]) + bytes((M.MAVLink_command_long_message.crc_extra,)))
    buf[10 + plen:12 + plen] = crc.to_bytes(2, "little")
    return bytes(buf)


@pytest.mark.parametrize("make_frame", [
    lambda: _arm(M.MAVLink(None, 245, 190)),                      # unsigned
    lambda: _arm(_signer(key=WRONG_KEY)),                         # wrong key
    _tampered_arm,
    _mavlink1_arm,
], ids=["unsigned", "wrong-key", "tampered", "mavlink1"])
def test_frames_without_a_valid_signature_are_refused(make_frame):
    bank, ep, (peer,) = _vehicle()
    peer.tr.write(make_frame())
    t = run(ep, peer, 0.0, 0.02)
    assert _arm_calls(bank) == 0 and acks(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == []
    assert (ep.stats.rx_bad_signature, ep.stats.rx_bad_frames) == (1, 0)
    peer.tr.write(_arm(_signer()))                                # the real client still gets through
    run(ep, peer, t, 0.02)
    assert _arm_calls(bank) == 1 and acks(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == [(0, 0)]


# --- SETUP_SIGNING ---------------------------------------------------------------------------
def _setup_signing(mav, key: bytes, timestamp: int) -> bytes:
    return mav.setup_signing_encode(1, 1, key, timestamp).pack(mav)


def test_setup_signing_is_refused_on_an_untrusted_link():
    bank, ep, (peer,) = _vehicle()
    new_key = bytes(range(50, 82))
    peer.tr.write(_setup_signing(_signer(), new_key, T0 + 5000))  # even correctly signed
    t = run(ep, peer, 0.0, 0.02)
    assert ep.stats.setup_signing_refused == 1
    assert any(b"SETUP_SIGNING" in bytes(m.text, "ascii") if isinstance(m.text, str) else b"SETUP_SIGNING" in m.text
               for m in peer.of("STATUSTEXT"))
    peer.tr.write(_arm(_signer(key=new_key)))                     # the new key does not work
    t = run(ep, peer, t, 0.02)
    peer.tr.write(_arm(_signer(timestamp=T0 + 2000)))             # the old one still does
    run(ep, peer, t, 0.02)
    assert _arm_calls(bank) == 1


def test_setup_signing_cannot_switch_signing_on_from_the_network():
    """An unsigned vehicle refuses SETUP_SIGNING on its ordinary links too: else anyone could set
    a key of their own and lock the operator out."""
    bank = FakeBank()
    veh, end = MemoryTransport.pair()
    ep = VehicleEndpoint(0, bank, veh, HOME)
    intruder = M.MAVLink(None, 77, 190)
    end.write(_setup_signing(intruder, bytes(range(50, 82)), T0 + 5000))
    t = run(ep, Peer(end), 0.0, 0.02)
    end.write(_arm(M.MAVLink(None, 245, 190)))
    run(ep, Peer(end), t, 0.02)
    assert not ep.signed and ep.stats.setup_signing_refused == 1 and _arm_calls(bank) == 1


def test_setup_signing_on_the_trusted_link_changes_the_key():
    """Link 1 is trusted (the vehicle's "USB"): SETUP_SIGNING is accepted there, unsigned too;
    an all-zero key switches signing off (MAVLink signing spec)."""
    bank, ep, (offboard, usb) = _vehicle(n_links=2, trusted_links=(1,))
    new_key = bytes(range(50, 82))
    usb.tr.write(_setup_signing(M.MAVLink(None, 245, 190), new_key, T0 + 5000))
    t = run(ep, usb, 0.0, 0.02)
    assert ep.stats.setup_signing_refused == 0
    offboard.tr.write(_arm(_signer(timestamp=T0 + 6000)))         # old key: refused now
    t = run(ep, offboard, t, 0.02)
    assert _arm_calls(bank) == 0
    offboard.tr.write(_arm(_signer(key=new_key, timestamp=T0 + 6000)))
    t = run(ep, offboard, t, 0.02)
    assert _arm_calls(bank) == 1
    usb.tr.write(_setup_signing(M.MAVLink(None, 245, 190), bytes(32), 0))
    t = run(ep, usb, t, 0.02)
    offboard.tr.write(_arm(M.MAVLink(None, 245, 190)))           # unsigned accepted again
    run(ep, offboard, t, 0.02)
    assert _arm_calls(bank) == 2 and not ep.signed


# --- command-source policy -------------------------------------------------------------------
def _setpoint(mav) -> bytes:
    return mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3576,
                                                    5.0, 0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)


def test_default_policy_lets_any_source_command_as_px4():
    bank = FakeBank()
    veh, end = MemoryTransport.pair()
    ep = VehicleEndpoint(0, bank, veh, HOME)
    end.write(_arm(M.MAVLink(None, 77, 190)) + _setpoint(M.MAVLink(None, 77, 190)))
    run(ep, Peer(end), 0.0, 0.02)
    assert _arm_calls(bank) == 1 and len(bank.setpoints) == 1


def test_restrictive_policy_refuses_a_foreign_source_with_a_status_text():
    bank = FakeBank()
    veh, end = MemoryTransport.pair()
    ep = VehicleEndpoint(0, bank, veh, HOME, command_sources=[(245, 190)])
    peer = Peer(end)
    foreign = M.MAVLink(None, 77, 190)
    for _ in range(3):
        end.write(_arm(foreign) + _setpoint(foreign)
                  + foreign.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6 << 16).pack(foreign)
                  + foreign.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 9.0, M.MAV_PARAM_TYPE_REAL32).pack(foreign))
    t = run(ep, peer, 0.0, 0.02)
    assert bank.calls == [] and bank.setpoints == [] and bank.params[0].get("MIS_TAKEOFF_ALT") == 2.5
    assert ep.stats.foreign_refused == 12 and ep.foreign_sources == {(77, 190): 12}
    texts = [m.text for m in peer.of("STATUSTEXT")]
    assert texts == ["Refused commands from 77/190: not listed"]   # once per source
    assert acks(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == [(M.MAV_RESULT_DENIED, 0)] * 3
    # reading stays open: parameters and requested messages answer anyone
    end.write(foreign.param_request_read_encode(1, 1, b"MIS_TAKEOFF_ALT", -1).pack(foreign))
    own = M.MAVLink(None, 245, 190)
    end.write(_arm(own) + _setpoint(own))
    run(ep, peer, t, 0.02)
    assert _arm_calls(bank) == 1 and len(bank.setpoints) == 1 and peer.of("PARAM_VALUE")


def test_command_sources_are_checked():
    with pytest.raises(ValueError, match="command_sources"):
        VehicleEndpoint(0, FakeBank(), MemoryTransport.pair()[0], HOME, command_sources=[(0, 190)])
    with pytest.raises(ValueError, match="trusted_links"):
        VehicleEndpoint(0, FakeBank(), MemoryTransport.pair()[0], HOME, trusted_links=(1,))


def test_cross_link_replay_over_udp_ports():
    """The issue's setup: the vehicle's offboard and ground-station UDP ports (as swarmlift sitl
    opens them), a signed arm sent to one and the same datagram replayed to the other by
    another socket."""
    import socket
    import time
    from sim.mavlink.transport import UdpTransport
    bank = FakeBank()
    links = [UdpTransport(0, 9, name="offboard"), UdpTransport(0, 9, name="gcs")]
    ep = VehicleEndpoint(0, bank, links, HOME, signing_key=KEY)
    client, attacker = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    try:
        def pump(t):
            for _ in range(20):
                ep.update(t)
                t += 0.004
                time.sleep(0.001)
            return t
        frame = _arm(_signer())
        client.sendto(frame, ("127.0.0.1", links[0].local_port))
        t = pump(0.0)
        assert _arm_calls(bank) == 1
        attacker.sendto(frame, ("127.0.0.1", links[1].local_port))
        attacker.sendto(frame, ("127.0.0.1", links[0].local_port))
        pump(t)
        assert _arm_calls(bank) == 1 and ep.stats.rx_bad_signature == 2 and ep.signing.counts.replayed == 2
    finally:
        client.close()
        attacker.close()
        ep.close()
