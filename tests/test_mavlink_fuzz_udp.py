"""Hostile traffic over REAL UDP sockets (issue 17): the simulated vehicle (World + PX4-style
autopilot behind VehicleEndpoint on a UdpTransport) and the flight stack's link (PymavlinkLink
on udpin://, as against PX4 SITL) are flooded from a third socket with random bytes, truncated
frames, frames with valid CRCs over garbage payloads, wrong lengths, unknown message ids,
64 KB datagrams and bursts of thousands of datagrams, while the vehicle hovers in HOLD. The
vehicle must keep holding its position and answer a command afterwards; the link must keep its
peer (the vehicle), its telemetry and its state. Lockstep on simulated time; the sockets are real."""
from __future__ import annotations

import socket

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import common as M

from flightstack.link import open_link
from mission import MISSION_DIR
from mission.loader import parse_mission
from protocol import wire
from sim.mavlink.endpoint import VehicleEndpoint
from sim.mavlink.transport import UdpTransport
from sim.world import World

TAKEOFF_M = 1.5


def _frame(rng, msg_id: int, payload: bytes, sysid: int, length: int | None = None) -> bytes:
    """A MAVLink 2 frame of `msg_id` with this payload and the right CRC (crc_extra of the id,
    when known): what a buggy or hostile sender with a working encoder produces."""
    n = len(payload) if length is None else length
    hdr = bytes([0xFD, n & 0xFF, 0, 0, int(rng.integers(0, 256)), sysid, int(rng.integers(0, 256)),
                 msg_id & 0xFF, (msg_id >> 8) & 0xFF, (msg_id >> 16) & 0xFF])
    cls = M.mavlink_map.get(msg_id)
    crc = wire.x25crc(hdr[1:] + payload + (bytes([cls.crc_extra]) if cls is not None else b""))
    return hdr + payload + crc.to_bytes(2, "little")


def _storm_datagrams(rng, k: int) -> list[bytes]:
    """One tick's worth of hostile datagrams (k: tick number), deterministic from rng."""
    ids = sorted(M.mavlink_map)
    mav = M.MAVLink(None, 1, 1)
    good = mav.local_position_ned_encode(0, 50.0, 50.0, -50.0, 9.0, 9.0, 9.0).pack(mav)   # a spoof from "1"
    out = []
    kind = k % 8
    if kind == 0:                                     # random bytes, sometimes with MAVLink magic
        junk = bytearray(rng.integers(0, 256, int(rng.integers(1, 1500)), dtype=np.uint8).tobytes())
        for pos in rng.integers(0, len(junk), 4):
            junk[pos] = 0xFD
        out.append(bytes(junk))
    elif kind == 1:                                   # truncated valid frames
        out.append(good[:int(rng.integers(1, len(good)))])
    elif kind == 2:                                   # valid CRC, garbage payload, any known id, any system
        mid = int(rng.choice(ids))
        payload = rng.integers(0, 256, int(rng.integers(1, 256)), dtype=np.uint8).tobytes()
        sysid = int(rng.choice([2, 7, 200, 255]))      # the vehicle's own id is for its own traffic
        out.append(_frame(rng, mid, payload, sysid))
    elif kind == 3:                                   # header length that lies (CRC over what it claims)
        payload = rng.integers(0, 256, 30, dtype=np.uint8).tobytes()
        out.append(_frame(rng, M.MAVLINK_MSG_ID_COMMAND_LONG, payload, 9, length=int(rng.integers(31, 256))))
        out.append(_frame(rng, M.MAVLINK_MSG_ID_HEARTBEAT, payload[:3], 9, length=0))
    elif kind == 4:                                   # unknown message ids
        mid = int(rng.integers(20000, 1 << 24))
        while mid in M.mavlink_map:
            mid += 1
        out.append(_frame(rng, mid, rng.integers(0, 256, 40, dtype=np.uint8).tobytes(), 1))
    elif kind == 5:                                   # one datagram as large as UDP allows
        out.append(rng.integers(0, 256, 65000, dtype=np.uint8).tobytes())
    elif kind == 6 and k % 64 == 6:                   # a burst: 2000 datagrams at once
        out += [bytes(rng.integers(0, 256, 200, dtype=np.uint8).tobytes())] * 2000
    else:                                             # MAVLink 1 frames and zero-length datagrams
        out.append(b"\xfe\x09\x00\x07\x01\x00" + bytes(9) + b"\x00\x00")
        out.append(b"")
    return out


@pytest.mark.timeout(120)
def test_vehicle_and_link_survive_a_udp_storm_and_keep_flying():
    d = yaml.safe_load((MISSION_DIR / "hover_short.yaml").read_text())
    d["robots"] = {"count": 1}
    d["physics_rate_hz"] = 250.0            # no cable in the loop: the stiff step is not needed
    m = parse_mission(d)
    world = World(m, seed=3)
    world.release_cable(0)
    link = open_link("udpin://127.0.0.1:0", 1)             # the companion listens, as against PX4 SITL
    veh = UdpTransport(0, link.transport.local_port, name="offboard")
    ep = VehicleEndpoint(0, world.autopilot, veh, m.home, gripper=lambda i, r: None)
    atk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    atk.bind(("127.0.0.1", 0))
    atk.setblocking(False)
    targets = [("127.0.0.1", veh.local_port), ("127.0.0.1", link.transport.local_port)]
    rng = np.random.default_rng(17)
    tel = link.telemetry
    sent = {"datagrams": 0, "bytes": 0, "dropped": 0}
    try:
        def tick(storm: bool = False, k: int = 0):
            ep.update(world.t_s)
            if storm:
                for dg in _storm_datagrams(rng, k):
                    for tgt in targets:
                        try:
                            atk.sendto(dg, tgt)
                            sent["datagrams"] += 1
                            sent["bytes"] += len(dg)
                        except (BlockingIOError, OSError):
                            sent["dropped"] += 1          # the kernel's buffer is full: a flood
            link.poll(world.t_s)
            world.step(world.ap_every)

        def wait(cond, timeout_s, what, storm=False):
            t_end = world.t_s + timeout_s
            k = 0
            while world.t_s < t_end:
                tick(storm, k)
                k += 1
                if cond():
                    return
            raise AssertionError(f"timed out: {what} (mode={tel.mode} pos={tel.position_m} armed={tel.armed})")

        def command(fn, *args, storm=False, **kw):
            pc = fn(world.t_s, *args, **kw)
            wait(lambda: pc.done, 5.0, pc.name, storm)
            assert pc.ok, pc
            return pc

        wait(lambda: tel.armable and tel.landed == "ON_GROUND", 10.0, "ready")
        command(link.command_arm)
        command(link.command_takeoff, altitude_m=TAKEOFF_M)
        wait(lambda: tel.mode == "HOLD" and abs(tel.position_m[2] - TAKEOFF_M) < 0.1, 15.0, "takeoff")
        t0 = world.t_s
        wait(lambda: world.t_s > t0 + 1.0, 2.0, "settle")
        p0 = world.state().robot_pos_m[0].copy()
        vehicle_addr = link.transport.peer
        bad0 = ep.stats.rx_bad_frames

        worst = 0.0
        for k in range(int(round(3.0 / (world.dt_s * world.ap_every)))):       # 3 s of storm
            tick(True, k)
            worst = max(worst, float(np.linalg.norm(world.state().robot_pos_m[0] - p0)))
            assert link.transport.peer == vehicle_addr                         # never diverted

        # the vehicle held its position through the storm and is still flying, armed, in HOLD
        assert sent["datagrams"] > 3000 and sent["bytes"] > 20_000_000, sent
        assert worst < 0.25, worst
        st = world.state()
        assert int(world.autopilot.mode[0]) == 3 and bool(world.autopilot.armed[0]) and not world.autopilot.failsafe[0]
        assert st.robot_pos_m[0][2] > TAKEOFF_M - 0.2
        assert ep.stats.handler_errors == 0, ep.stats.last_error
        assert ep.stats.rx_bad_frames > bad0 + 100
        # ... and answers: a fresh command is acknowledged; a heartbeat arrives within 1.2 s
        hb = tel.heartbeat_t_s
        command(link.command_hold)
        wait(lambda: tel.heartbeat_t_s > hb, 1.2, "a heartbeat after the storm")
        # the link kept its state: the vehicle's own estimate, not the spoofed 50 m position
        t1 = world.t_s
        wait(lambda: world.t_s > t1 + 0.3, 1.0, "fresh telemetry")
        assert tel.armed and tel.mode == "HOLD" and tel.landed == "IN_AIR"
        assert np.linalg.norm(tel.position_m - world.state().robot_pos_m[0]) < 0.15, (tel.position_m, p0)
        assert link.transport.peer == vehicle_addr
        # and it still flies: land and disarm on command
        command(link.command_land)
        wait(lambda: tel.landed == "ON_GROUND" and not tel.armed, 20.0, "landed and disarmed")
    finally:
        atk.close()
        link.close()
        ep.close()
        world.close()
