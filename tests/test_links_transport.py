"""Autopilot links over their transports (URLs, UDP, serial pty, lockstep memory) and against
random but valid frames, with the scripted PX4-like peer of tests/link_fakes.py."""
from __future__ import annotations

import math
import os
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.link import open_link
from protocol import px4_modes
from flightstack.link.pymavlink_link import PymavlinkLink
from protocol.transport import MemoryTransport
from tests.link_fakes import SYSID, FakePx4


def test_open_link_urls():
    with pytest.raises(ValueError, match="transport"):
        open_link("memory://", 1)
    with pytest.raises(ValueError, match="unknown scheme"):
        open_link("tcp://127.0.0.1:5760", 1)
    with pytest.raises(ValueError, match="serial"):
        open_link("serial:///dev/ttyUSB0", 1)
    with pytest.raises(ValueError, match="memory://"):
        open_link("mavsdk+udpin://0.0.0.0:14540", 1, transport=MemoryTransport.pair()[1])
    with pytest.raises(ValueError, match="host:port"):
        open_link("udpin://127.0.0.1", 1)
    link = open_link("udpin://127.0.0.1:0", 2)
    try:
        assert isinstance(link, PymavlinkLink) and link.target_sysid == 2
        assert link.transport.local_port > 0
    finally:
        link.close()
    assert link.command_arm(0.0).error == "link closed"


def test_udp_loopback_link_talks_to_px4_sitl_style_peer():
    """Autopilot socket sends to the link's udpin port first (PX4 SITL: 14580+i -> 14540+i)."""
    link = open_link("udpin://127.0.0.1:0", SYSID)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    try:
        class _Tx:
            def write(self, data):
                sock.sendto(data, ("127.0.0.1", link.transport.local_port))
        px4 = M.MAVLink(_Tx(), srcSystem=SYSID, srcComponent=1)
        px4.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 129, px4_modes.custom_mode(6), 4)
        px4.local_position_ned_send(0, 3.0, 4.0, -5.0, 0, 0, 0)
        import time
        deadline = time.monotonic() + 2.0
        while not link.connected and time.monotonic() < deadline:
            link.poll(time.monotonic())
            time.sleep(0.005)
        assert link.telemetry.mode == "OFFBOARD" and link.telemetry.armed
        np.testing.assert_allclose(link.telemetry.position_m, [4.0, 3.0, 5.0])
        data, _ = sock.recvfrom(65535)          # the link answered to our address
        parser = M.MAVLink(None)
        msgs = parser.parse_buffer(data)
        assert msgs and msgs[0].get_srcSystem() == SYSID
    finally:
        sock.close()
        link.close()


def test_serial_link_over_a_pty():
    pytest.importorskip("serial")
    master, slave = os.openpty()
    link = open_link(f"serial://{os.ttyname(slave)}:57600", SYSID)
    try:
        class _Pty:
            def write(self, data):
                os.write(master, data)
        px4 = M.MAVLink(_Pty(), srcSystem=SYSID, srcComponent=1)
        px4.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 1, px4_modes.custom_mode(4, 3), 4)
        px4.local_position_ned_send(0, 1.0, 2.0, -3.0, 0, 0, 0)
        import time
        deadline = time.monotonic() + 2.0
        while not (link.connected and np.isfinite(link.telemetry.position_m).all()) and time.monotonic() < deadline:
            link.poll(time.monotonic())
            time.sleep(0.01)
        assert link.telemetry.mode == "HOLD"
        np.testing.assert_allclose(link.telemetry.position_m, [2.0, 1.0, 3.0])
        os.set_blocking(master, False)
        msgs = M.MAVLink(None).parse_buffer(os.read(master, 4096)) or []
        assert any(m.get_type() == "HEARTBEAT" and m.type == M.MAV_TYPE_ONBOARD_CONTROLLER for m in msgs)
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_lockstep_bytes_are_deterministic():
    """Same inputs and now_s -> the link writes the same bytes (no wall clock in lockstep)."""
    def run():
        vehicle_end, peer_end = MemoryTransport.pair()
        px4 = FakePx4(vehicle_end)
        link = PymavlinkLink(peer_end, SYSID)
        out = bytearray()
        for k in range(300):
            t = k * 0.02
            if k % 50 == 0:
                px4.heartbeat()
            px4.mav.local_position_ned_send(k, 0.01 * k, 0, -1, 0, 0, 0)
            link.poll(t)
            if k == 60:
                link.command_takeoff(t)
            link.send_setpoint(t, acceleration_m_s2=(0.1, 0.0, 0.2), yaw_rad=0.5)
            data = vehicle_end.read()
            out += data                 # never acked: the takeoff's retries are in there too
        return bytes(out)
    a, b = run(), run()
    assert len(a) > 10_000 and a == b


def test_valid_frames_with_random_payloads_never_raise():
    """CRC-correct frames of every message the link decodes, with random payload bytes (NaN,
    inf, zero quaternions, absurd enums): poll must not raise and telemetry stays typed."""
    rng = np.random.default_rng(11)
    vehicle_end, peer_end = MemoryTransport.pair()
    link = PymavlinkLink(peer_end, SYSID)
    ids = [M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
           M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_SYSTEM_TIME,
           M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_COMMAND_ACK,
           M.MAVLINK_MSG_ID_STATUSTEXT]
    link.command_arm(0.0)
    for k in range(3000):
        mid = ids[k % len(ids)]
        cls = M.mavlink_map[mid]
        payload = rng.integers(0, 256, size=cls.unpacker.size, dtype=np.uint8).tobytes()
        header = bytes([0xFD, len(payload), 0, 0, k & 0xFF, SYSID, 1, mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16])
        crc = M.x25crc(header[1:] + payload)
        crc.accumulate(bytes([cls.crc_extra]))
        vehicle_end.write(header + payload + crc.crc.to_bytes(2, "little"))
        link.poll(k * 0.001)
    assert link.stats["messages"] > 2500
    t = link.telemetry
    assert isinstance(t.mode, str) and isinstance(t.landed, str) and t.quaternion_wxyz.shape == (4,)
    assert isinstance(t.gnss_time_us, int) and isinstance(t.armable, bool)


def test_frames_quaternion_paths_bit_identical():
    """protocol.frames' attitude conversions: the plain-float path (one quaternion, list/tuple/(4,)
    array) and the batched (N, 4) path give the bytes of the numpy reference, signed zeros and
    NaN rows included."""
    from protocol import frames

    def ref_mul(a, b):
        aw, ax, ay, az = a
        bw, bx, by, bz = b
        return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                         aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])

    def ref(q, left):
        out = ref_mul(ref_mul(left, np.asarray(q, dtype=float)), np.array([0.0, 1.0, 0.0, 0.0]))
        return out if out[0] >= 0 else -out

    s = math.sqrt(0.5)
    to_ned, to_enu = np.array([0.0, s, s, 0.0]), np.array([0.0, s, s, 0.0]) * np.array([1.0, -1.0, -1.0, -1.0])
    rng = np.random.default_rng(3)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:6] = [[1, 0, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1], [-0.0, 0, 0, 0], [math.nan, 0, 0, 0], [0.5, -0.5, 0.5, -0.5]]
    for fn, left in ((frames.quat_enu_flu_to_ned_frd, to_ned), (frames.quat_ned_frd_to_enu_flu, to_enu)):
        want = np.array([ref(r, left) for r in q])
        assert fn(q).tobytes() == want.tobytes()
        for r, w in zip(q, want):
            for arg in (r, r.tolist(), tuple(r.tolist())):
                assert fn(arg).tobytes() == w.tobytes()
