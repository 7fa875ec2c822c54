"""Bad traffic never crashes a vehicle endpoint, never moves it, and cannot stall the sim:
random bytes, truncated frames, wrong lengths/CRCs, random field values in every handled
message, NaN/absurd setpoints, commands for other ids, floods (memory and UDP)."""
from __future__ import annotations

import gc
import math
import socket
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim.mavlink.endpoint import MAX_RX_BYTES_PER_UPDATE, VehicleEndpoint
from sim.mavlink.telemetry import signing_timestamp
from protocol.transport import MemoryTransport
from sim.mavlink.transport import UdpTransport
from test_mavlink_endpoint import HOME, FakeBank, Peer, acks, run

M = mavlink


def _setup(**kw):
    bank = FakeBank()
    veh, peer_end = MemoryTransport.pair(capacity_bytes=kw.pop("capacity_bytes", 1 << 20))
    ep = VehicleEndpoint(0, bank, veh, HOME, gripper=lambda i, r: None, **kw)
    return bank, ep, Peer(peer_end), peer_end


def _arm_frame(seq=0) -> bytes:
    mav = M.MAVLink(None, 245, 190)
    mav.seq = seq
    return mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)


def _assert_alive(ep, peer, t):
    """Still streams heartbeats and still obeys a valid command afterwards."""
    peer.rx.clear()
    peer.tr.write(_arm_frame())
    run(ep, peer, t, 1.1)
    assert peer.of("HEARTBEAT") and acks(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == [(0, 0)]


def test_random_bytes_then_valid_command():
    bank, ep, peer, end = _setup()
    rng = np.random.default_rng(1)
    t = 0.0
    for k in range(200):                                   # 200 x 1 KiB of noise, some with MAVLink magic
        junk = bytearray(rng.integers(0, 256, 1024, dtype=np.uint8).tobytes())
        for pos in rng.integers(0, 1024, 8):
            junk[pos] = 0xFD if pos % 2 else 0xFE
        end.write(bytes(junk))
        ep.update(t)
        t += 0.004
    assert ep.stats.rx_bad_frames > 50 and ep.stats.handler_errors == 0
    assert not bank.armed[0] and not bank.setpoints and not [c for c in bank.calls if c[0] != "arm"]
    # a frame the noise swallowed (a fake header claimed its bytes) may be lost; the parser resyncs
    end.write(_arm_frame() * 3)
    run(ep, peer, t, 0.1)
    _assert_alive(ep, peer, t + 0.1)


def test_truncated_wrong_length_and_wrong_crc_frames_are_not_obeyed():
    bank, ep, peer, end = _setup()
    good = _arm_frame()
    t = 0.0
    for cut in range(1, len(good)):                       # every truncation, then a fresh frame start
        end.write(good[:cut])
        ep.update(t)
        t += 0.004
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    bad_len = bytearray(good)
    bad_len[1] = (bad_len[1] + 3) % 256
    bad_payload = bytearray(good)
    bad_payload[12] ^= 0x01
    for frame in (bad_crc, bad_len, bad_payload):
        end.write(bytes(frame) + bytes(300))              # padding flushes any frame waiting for bytes
        ep.update(t)
        t += 0.004
    assert not bank.armed[0] and not [c for c in bank.calls if c[0] == "arm"]
    assert ep.stats.rx_bad_frames >= 3 and ep.stats.handler_errors == 0
    _assert_alive(ep, peer, t)


def _random_value(rng, ftype):
    kind = rng.integers(0, 6)
    if ftype in ("float", "double"):
        return [math.nan, math.inf, -math.inf, 3.0e38, -1.0, float(rng.normal() * 1e3)][kind]
    if ftype == "char":
        return bytes(rng.integers(32, 127, int(rng.integers(0, 17)), dtype=np.uint8).tobytes())
    bits = int(ftype.replace("uint", "").replace("int", "").replace("_t", ""))
    signed = not ftype.startswith("uint")
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    return int([lo, hi, 0, 1, int(rng.integers(lo, hi, endpoint=True)), int(rng.integers(0, 3))][kind])


HANDLED = ["COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED", "TIMESYNC",
           "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "MISSION_REQUEST_LIST", "MISSION_COUNT",
           "MISSION_CLEAR_ALL", "HEARTBEAT", "SET_ATTITUDE_TARGET", "MANUAL_CONTROL"]


def test_random_field_values_in_every_handled_message():
    """Valid frames whose fields are NaN/inf/extremes/random: no handler raises, no absurd setpoint
    reaches the autopilot, telemetry keeps flowing."""
    bank, ep, peer, end = _setup()
    rng = np.random.default_rng(7)
    mav = M.MAVLink(end, 245, 190)
    classes = {name: M.mavlink_map[getattr(M, f"MAVLINK_MSG_ID_{name}")] for name in HANDLED}
    sent = 0
    t = 0.0
    for k in range(1500):
        name = HANDLED[k % len(HANDLED)]
        cls = classes[name]
        fields = []
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))      # wire order
        for fname, ftype in zip(cls.fieldnames, cls.fieldtypes):           # constructor order
            alen = lengths[fname]
            if ftype == "char" or alen == 0:
                v = _random_value(rng, ftype)
                if fname == "target_system" and rng.random() < 0.7:
                    v = 1                                  # mostly aimed at this vehicle
                if fname == "target_component" and rng.random() < 0.7:
                    v = 1
                if fname == "command" and rng.random() < 0.7:
                    v = int(rng.choice([400, 22, 21, 176, 211, 512, 511, 510, 520, 192, 34, 178]))
                if fname == "coordinate_frame" and rng.random() < 0.7:
                    v = M.MAV_FRAME_LOCAL_NED
                fields.append(v)
            else:
                fields.append([_random_value(rng, ftype) for _ in range(alen)])
        mav.send(cls(*fields))
        sent += 1
        if k % 10 == 9:
            ep.update(t)
            peer.poll()
            t += 0.004
    run(ep, peer, t, 1.0)
    assert ep.stats.handler_errors == 0, ep.stats.last_error
    assert ep.stats.rx_messages == sent and ep.stats.commands > 200
    for _, sp, _ in bank.setpoints:                         # what passed the checks is sane
        for v, lim in ((sp.position_m, 1e5), (sp.velocity_m_s, 100), (sp.acceleration_m_s2, 100)):
            fin = [c for c in v if not math.isnan(c)]
            assert all(math.isfinite(c) for c in fin) and math.sqrt(sum(c * c for c in fin)) <= lim
    for _, att, _ in bank.attitudes:                        # attitude targets that passed: finite, in range
        assert 0.0 <= att.thrust <= 1.0
        if att.quaternion_wxyz is not None:
            assert abs(math.sqrt(sum(c * c for c in att.quaternion_wxyz)) - 1.0) < 1e-9
        assert all(math.isfinite(c) and abs(c) <= 100.0 for c in att.body_rates_rad_s if not math.isnan(c))
    for call in bank.calls:                                 # guidance targets that passed: finite or NaN (keep)
        if call[0] == "reposition":
            assert all(math.isnan(c) or abs(c) < 2.1e7 for c in call[2])
    assert ep.stats.setpoints_rejected > 0
    assert len(peer.of("HEARTBEAT")) >= 2 and len(peer.of("LOCAL_POSITION_NED")) > 50


def test_commands_for_other_systems_are_never_obeyed():
    bank, ep, peer, end = _setup()
    mav = M.MAVLink(end, 245, 190)
    for ts in list(range(2, 256)):
        mav.command_long_send(ts, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)
        mav.set_position_target_local_ned_send(0, ts, 1, M.MAV_FRAME_LOCAL_NED, 3135, 0, 0, 0, 0, 0, 0, 5, 5, 5, 0, 0)
    for tc in (2, 100, 190, 255):
        mav.command_long_send(1, tc, M.MAV_CMD_NAV_TAKEOFF, 0, *[math.nan] * 7)
    run(ep, peer, 0.0, 0.2)
    assert not bank.calls and not bank.setpoints and not peer.of("COMMAND_ACK")
    assert ep.stats.ignored_other_target == 2 * 254 + 4


def test_memory_flood_is_bounded_per_update():
    """10 MB of valid setpoints at once: each update reads at most the byte budget, stays fast,
    and the pipe refuses what does not fit (counted), so memory cannot grow without bound."""
    bank, ep, peer, end = _setup(capacity_bytes=1 << 20)
    mav = M.MAVLink(None, 245, 190)
    frame = mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3135, 0, 0, 0, 0, 0, 0,
                                                     0.1, 0, 0, 0, 0).pack(mav)
    chunk = frame * 1000
    for _ in range(10_000_000 // len(chunk)):
        end.write(chunk)
    assert end.dropped_bytes > 8_000_000
    cpu, rx = [], []
    gc.collect()
    gc.disable()        # a full collection of the test session's heap inside one update is not the update's cost
    for k in range(20):
        before, c0 = ep.stats.rx_bytes, time.process_time()
        ep.update(0.004 * k)
        cpu.append(time.process_time() - c0)
        rx.append(ep.stats.rx_bytes - before)
    gc.enable()
    assert 0 < max(rx) <= MAX_RX_BYTES_PER_UPDATE
    per_frame = MAX_RX_BYTES_PER_UPDATE // len(frame)
    assert ep.stats.setpoints_accepted >= 20 * (per_frame - 1)
    # ~2 ms per update here (16 kB of setpoints); the bound is for "bounded", not for speed
    assert max(cpu) < 0.25, f"update {cpu.index(max(cpu))} took {max(cpu):.3f} s of CPU: {[round(c, 4) for c in cpu]}"
    assert ep.stats.handler_errors == 0


def test_udp_flood_is_bounded_and_vehicle_keeps_answering():
    bank = FakeBank()
    tr = UdpTransport(0, 9, name="offboard")                # ephemeral port; sends go to the discard port
    ep = VehicleEndpoint(0, bank, tr, HOME)
    cli = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    cli.bind(("127.0.0.1", 0))
    cli.setblocking(False)
    try:
        junk = bytes(range(256)) * 5
        sent = 0
        for _ in range(3000):                               # ~3.8 MB of garbage datagrams
            try:
                cli.sendto(junk, ("127.0.0.1", tr.local_port))
                sent += 1
            except BlockingIOError:
                break
        worst, t = 0.0, 0.0
        for _ in range(30):
            before = ep.stats.rx_bytes
            c0 = time.process_time()
            ep.update(t)
            worst = max(worst, time.process_time() - c0)
            assert ep.stats.rx_bytes - before <= MAX_RX_BYTES_PER_UPDATE + len(junk)
            t += 0.004
        assert sent > 100 and ep.stats.rx_bytes > 0 and worst < 0.25, (sent, ep.stats, worst)
        assert tr.peer == cli.getsockname()                  # learned from the first datagram
        # drain what the kernel kept, then a valid command is still obeyed (the partial fake frame
        # the junk ends with is dropped at its datagram's end, so one send is enough)
        for _ in range(400):
            ep.update(t)
            t += 0.004
        cli.sendto(_arm_frame(), ("127.0.0.1", tr.local_port))
        deadline = time.time() + 2.0
        while not bank.armed[0] and time.time() < deadline:
            ep.update(t)
            t += 0.004
        assert bank.armed[0] and ep.stats.handler_errors == 0
    finally:
        cli.close()
        ep.close()


def test_signed_vehicle_ignores_replayed_frames():
    """A captured signed command replayed later (same timestamp) is refused."""
    key = bytes(range(1, 33))
    bank, ep, peer, end = _setup(signing_key=key)
    signer = M.MAVLink(None, 245, 190)
    signer.signing.secret_key, signer.signing.sign_outgoing = key, True
    signer.signing.timestamp = signing_timestamp(0.0) + 1000
    frame = signer.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(signer)
    end.write(frame)
    run(ep, peer, 0.0, 0.01)
    assert bank.armed[0]
    bank.armed[0] = False
    end.write(frame)                                        # replay
    run(ep, peer, 0.01, 0.01)
    assert not bank.armed[0] and ep.stats.rx_bad_signature == 1



def test_real_vehicle_stays_safe_under_bad_setpoints_and_noise():
    """Real World + AutopilotBank: a hovering OFFBOARD vehicle fed NaN/absurd setpoints and junk
    between its valid 50 Hz stream holds its position; when only junk is left, the offboard-loss
    failsafe puts it in hold (it does not fall or fly off)."""
    from mission.loader import parse_mission
    from sim.world import World
    mission = parse_mission({"name": "fuzz", "payload": {"mass_kg": 1.0},
                             "robots": {"list": [{"start_m": [3.0, 0.0, 0.0], "attached": False}]}})
    world = World(mission, seed=3)
    try:
        veh, end = MemoryTransport.pair()
        ep = VehicleEndpoint(0, world.autopilot, veh, mission.home, gripper=lambda i, r: None)
        peer = Peer(end)
        rng = np.random.default_rng(5)
        nan = math.nan

        def fly(dur, each_tick=None):
            for _ in range(int(round(dur / (world.dt_s * world.ap_every)))):
                ep.update(world.t_s)
                peer.poll()
                if each_tick:
                    each_tick()
                world.step(world.ap_every)

        peer.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 1.5, M.MAV_PARAM_TYPE_REAL32)
        fly(0.5)                                                        # estimator converges first
        peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        peer.command(M.MAV_CMD_NAV_TAKEOFF, *[nan] * 7)
        fly(3.5)
        assert acks(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == [(0, 0)] and acks(peer, M.MAV_CMD_NAV_TAKEOFF) == [(0, 0)]
        p0 = world.state().robot_pos_m[0].copy()
        assert 1.2 < p0[2] < 2.0, p0
        target_ned = (p0[1], p0[0], -p0[2])
        tick = [0]

        def valid():
            tick[0] += 1
            if tick[0] % 5 == 0:                             # 50 Hz position stream
                peer.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3576, *target_ned,
                                                            0, 0, 0, 0, 0, 0, 0, 0)

        def hostile():
            valid()
            s = peer.mav.set_position_target_local_ned_send
            s(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3135, 0, 0, 0, 0, 0, 0, nan, nan, nan, 0, 0)
            s(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3135, 0, 0, 0, 0, 0, 0, 1e4, -1e4, 1e4, 0, 0)
            s(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3576, 1e9, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
            s(0, 2, 1, M.MAV_FRAME_LOCAL_NED, 3135, 0, 0, 0, 0, 0, 0, 50, 50, 50, 0, 0)     # another vehicle's
            end.write(rng.integers(0, 256, 200, dtype=np.uint8).tobytes())

        fly(1.0, valid)
        peer.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)                    # OFFBOARD
        fly(1.0, valid)
        assert int(world.autopilot.mode[0]) == 5
        worst = 0.0
        for _ in range(2):
            fly(1.0, hostile)
            worst = max(worst, float(np.linalg.norm(world.state().robot_pos_m[0] - p0)))
        assert worst < 0.3, worst
        # junk in the byte stream swallows some frames whole (as on a real serial link); most arrive
        assert ep.stats.setpoints_rejected >= 2 * 250 * 3 // 2 and ep.stats.handler_errors == 0
        assert ep.stats.setpoints_accepted >= (1 + 1 + 2) * 50 * 0.6
        assert int(world.autopilot.mode[0]) == 5 and not world.autopilot.failsafe[0]
        fly(2.5, lambda: end.write(rng.integers(0, 256, 100, dtype=np.uint8).tobytes()))   # stream lost
        st = world.state()
        assert world.autopilot.failsafe[0] or int(world.autopilot.mode[0]) == 3    # hold (AUTO.LOITER)
        assert int(world.autopilot.mode[0]) != 5 and st.robot_pos_m[0][2] > 1.0
        assert np.linalg.norm(st.robot_pos_m[0][:2] - p0[:2]) < 0.5
        hb = peer.of("HEARTBEAT")[-1]
        assert hb.custom_mode != 6 << 16
    finally:
        world.close()


def test_broken_or_nan_estimates_never_raise():
    """An autopilot whose estimate raises, or is all NaN, cannot take the endpoint down."""
    class Raising(FakeBank):
        def estimate(self, i):
            raise RuntimeError("estimator exploded")

    class NaNBank(FakeBank):
        def __init__(self):
            super().__init__()
            self.pos[:] = self.vel[:] = self.acc[:] = self.quat[:] = self.rates[:] = math.nan

        def estimate(self, i):
            e = super().estimate(i)
            e.thrust_setpoint = e.battery_remaining = math.nan
            return e

    for cls, errors in ((Raising, True), (NaNBank, False)):
        bank = cls()
        veh, end = MemoryTransport.pair()
        ep = VehicleEndpoint(0, bank, veh, HOME)
        peer = Peer(end)
        peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        run(ep, peer, 0.0, 1.0)
        assert acks(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == [(0, 0)]          # commands still work
        assert (ep.stats.handler_errors > 0) == errors, ep.stats.last_error
        if not errors:
            assert len(peer.of("LOCAL_POSITION_NED")) >= 49 and math.isnan(peer.of("LOCAL_POSITION_NED")[0].x)
            assert len(peer.of("HEARTBEAT")) == 1


# --- hand-packed frames and the fast companion-side scanner vs pymavlink -------------------------
from pymavlink.generator import mavcrc  # noqa: E402

from flightstack.link import pymavlink_link  # noqa: E402
from protocol import wire as link_wire  # noqa: E402
from sim.mavlink import wire as sim_wire  # noqa: E402

_INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
               "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
               "int64_t": (-2**63, 2**63 - 1)}


def _random_fields(cls, rng):
    """Random values for every field (0 and NaN often: truncation and NaN encoding are covered)."""
    out = []
    for ftype, n in zip(cls.fieldtypes, cls.array_lengths):
        def one():
            if ftype in ("float", "double"):
                return float(rng.choice([0.0, math.nan, -0.0, rng.normal(0, 1e3), math.inf]))
            lo, hi = _INT_RANGES[ftype.replace("_mavlink_version", "")]
            return 0 if rng.random() < 0.3 else int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64)
                                                     if lo == 0 else rng.integers(lo, hi, endpoint=True))
        out.append([one() for _ in range(n)] if n else one())
    return out


def test_crc_matches_pymavlink_slow_crc():
    """protocol.crc.x25 (the one implementation: the codec's frames and the batched telemetry's)
    against pymavlink's reference: whole buffers, and a slice then a CRC_EXTRA byte on each input
    type it gets (bytes from the codec, a uint8 array in the telemetry kernel, bytearray)."""
    rng = np.random.default_rng(3)
    for n in [0, 1, 2, 17, 255, 300]:
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert link_wire.x25crc(data) == mavcrc.x25crc_slow(data).crc
        start, stop = sorted(int(k) for k in rng.integers(0, n + 1, 2))
        extra = int(rng.integers(0, 256))
        ref = mavcrc.x25crc_slow(data[start:stop] + bytes((extra,))).crc
        for buf in (data, bytearray(data), np.frombuffer(data, dtype=np.uint8)):
            assert link_wire.x25(buf, start, stop, extra) == ref
            assert link_wire.x25(buf, start, stop, -1) == mavcrc.x25crc_slow(data[start:stop]).crc


def test_every_hand_packed_type_is_byte_identical_to_pymavlink():
    rng = np.random.default_rng(4)
    packers = [(sim_wire, p) for p in sim_wire.PACKERS.values()] + [
        (link_wire, p) for p in (pymavlink_link._SETPOINT, pymavlink_link._COMMAND_LONG, pymavlink_link._HEARTBEAT)]
    assert {p.cls.msgname for _, p in packers} >= {"HEARTBEAT", "SYS_STATUS", "GPS_RAW_INT", "VFR_HUD",
                                                    "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG"}
    for mod, p in packers:
        for k in range(60):
            fields = _random_fields(p.cls, rng)
            if p.cls.fieldtypes[-1] == "uint8_t_mavlink_version":
                fields[-1] = 3
            mav = M.MAVLink(None, int(rng.integers(1, 256)), int(rng.integers(0, 256)))
            mav.seq = int(rng.integers(0, 256))
            ours = p.frame(mav, fields)
            theirs = p.cls(*fields).pack(mav)
            assert ours == theirs, (p.cls.msgname, fields)
            parsed = M.MAVLink(None).parse_buffer(ours)
            assert len(parsed) == 1 and parsed[0].get_msgId() == p.cls.id


def test_encoder_send_writes_the_same_bytes_as_pymavlink_send():
    """Every stream the vehicle hand-packs, from a tilted, moving estimate: same frames, same
    sequence numbers as encoding the message object with pymavlink."""
    bank = FakeBank()
    bank.pos[0], bank.vel[0], bank.acc[0] = (3.0, -2.0, 5.5), (0.4, 0.3, -0.2), (0.1, 0.0, 0.3)
    bank.quat[0] = np.array([0.95, 0.05, -0.1, 0.28]) / np.linalg.norm([0.95, 0.05, -0.1, 0.28])
    veh, _ = MemoryTransport.pair()
    ep = VehicleEndpoint(0, bank, veh, HOME, gripper=lambda i, r: None)
    est = bank.estimate(0)
    from sim.mavlink.telemetry import ID
    from sim.mavlink.telemetry import KINDS
    fast_ids = [i for i in ID.values() if i in sim_wire.PACKERS or i in KINDS]
    assert len(fast_ids) >= 11

    class Sink:
        def __init__(self):
            self.parts = []

        def write(self, b):
            self.parts.append(bytes(b))
    a, b = Sink(), Sink()
    ma, mb = M.MAVLink(a, 1, 1), M.MAVLink(b, 1, 1)
    ma.seq = mb.seq = 250                          # wraps past 255
    for t in (0.0, 0.02, 1.234):
        for mid in fast_ids:
            assert ep.encoder.send(ma, mid, est, t, armable=bool(mid % 2))
            mb.send(ep.encoder.build(mid, est, t, armable=bool(mid % 2)))
    assert a.parts == b.parts and len(a.parts) == 3 * len(fast_ids) and ma.seq == mb.seq


def _mixed_stream(rng):
    """Telemetry of many types, STATUSTEXT (strings), MAVLink 1, unknown ids, bad CRCs, junk."""
    mav = M.MAVLink(None, 1, 1)
    out = []
    for k in range(400):
        r = rng.random()
        if r < 0.55:
            cls = [M.MAVLink_local_position_ned_message, M.MAVLink_attitude_quaternion_message,
                   M.MAVLink_highres_imu_message, M.MAVLink_heartbeat_message, M.MAVLink_command_ack_message,
                   M.MAVLink_global_position_int_message, M.MAVLink_sys_status_message][k % 7]
            f = _random_fields(cls, rng)
            if cls is M.MAVLink_heartbeat_message:
                f[-1] = 3
            out.append(cls(*f).pack(mav))
        elif r < 0.65:
            out.append(mav.statustext_encode(4, b"hello %d" % k).pack(mav))
        elif r < 0.7:
            out.append(mav.home_position_encode(1, 2, 3, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 5).pack(mav))
        elif r < 0.75:
            out.append(mav.heartbeat_encode(1, 2, 3, 4, 5, 3).pack(mav, force_mavlink1=True))
        elif r < 0.8:
            fr = bytearray(mav.local_position_ned_encode(1, 1, 2, 3, 4, 5, 6).pack(mav))
            fr[-1] ^= 0x55                          # bad CRC
            out.append(bytes(fr))
        elif r < 0.85:
            out.append(b"\xfd\x03\x00\x00\x07\x01\x01\x39\x30\x00abc\x00\x00")   # unknown id 12345
        else:
            out.append(rng.integers(0, 256, int(rng.integers(1, 30)), dtype=np.uint8).tobytes())
    return b"".join(out)


def _as_dict(data_chunk, m):
    if type(m) is link_wire.Frame:
        return (m.msg_id, m.src_system, m.src_component, link_wire.decode(data_chunk, m)._asdict())
    d = m.to_dict()
    d.pop("mavpackettype", None)
    return (m.get_msgId(), m.get_srcSystem(), m.get_srcComponent(), d if m.get_msgId() >= 0 else None)


def _same(a, b):
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (a != a and b != b)
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def test_fast_scanner_sees_what_pymavlink_sees_in_any_chunking():
    rng = np.random.default_rng(5)
    stream = _mixed_stream(rng)
    ref_mav = M.MAVLink(None)
    ref_mav.robust_parsing = True
    ref = [_as_dict(None, m) for m in ref_mav.parse_buffer(stream)]
    assert sum(1 for r in ref if r[0] < 0) > 20 and len(ref) > 350
    for trial in range(4):
        mav = M.MAVLink(None)
        mav.robust_parsing = True
        got, pos, fast = [], 0, 0
        while pos < len(stream):
            n = int(rng.integers(1, 2000)) if trial else len(stream)
            chunk = stream[pos:pos + n]
            msgs = link_wire.parse(mav, chunk)
            fast += sum(1 for m in msgs if type(m) is link_wire.Frame)
            got += [_as_dict(chunk, m) for m in msgs]
            pos += n
        assert fast > 150
        assert len(got) == len(ref) and all(_same(g, r) for g, r in zip(got, ref)), trial
