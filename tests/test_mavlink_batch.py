"""The snapshot telemetry framed in one compiled call (sim/mavlink/telemetry_kernels.py) against a
per-robot reference: the fields as the Python encoders computed them before, packed by pymavlink
itself (its header, sequence number, truncation and CRC); and the endpoints updated together
against the same endpoints updated one by one."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from protocol.constants import SIM_GNSS_EPOCH_UNIX_S
from protocol.transport import MemoryTransport
from sim.mavlink.endpoint import VehicleEndpoint, update_endpoints
from sim.mavlink.telemetry import ID, KINDS, SwarmSnapshots, TelemetryBatch, message_of
from test_mavlink_endpoint import HOME, FakeBank

_A, _E2 = 6378137.0, 6.69437999014e-3


# ---- the reference: the per-robot Python encoders as they were, on plain floats ----------------
def _euler(w, x, y, z):
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _geo(e, n, u, lat0_deg, lon0_deg, alt0_m):
    if not math.isfinite(e + n + u):
        return math.nan, math.nan, math.nan
    lat0 = math.radians(lat0_deg)
    s = math.sin(lat0)
    r_n = _A / math.sqrt(1 - _E2 * s * s)
    r_m = r_n * (1 - _E2) / (1 - _E2 * s * s)
    return lat0_deg + math.degrees(n / r_m), lon0_deg + math.degrees(e / (r_n * math.cos(lat0))), alt0_m + u


def _clamp(x, lo, hi):
    if not math.isfinite(x):
        return 0 if math.isnan(x) else (hi if x > 0 else lo)
    return int(min(max(round(x), lo), hi))


def _hdg(yaw):
    return 65535 if not math.isfinite(yaw) else int(round(math.degrees(yaw) * 100)) % 36000


def reference_fields(name, rows, i, t_s, home=(HOME.lat_deg, HOME.lon_deg, HOME.alt_m)):
    pos_enu, pos_ned, vel_ned = (r[i] for r in rows.pose())
    q_ned, rates = (r[i] for r in rows.att())
    tb = int(t_s * 1000) & 0xFFFFFFFF
    if name == "SYSTEM_TIME":
        return (int(round((SIM_GNSS_EPOCH_UNIX_S + t_s) * 1e6)), tb)
    if name == "ATTITUDE":
        return (tb, *_euler(*q_ned), *rates)
    if name == "ATTITUDE_QUATERNION":
        return (tb, *q_ned, *rates, (0.0, 0.0, 0.0, 0.0))
    if name == "LOCAL_POSITION_NED":
        return (tb, *pos_ned, *vel_ned)
    lat, lon, alt = _geo(*pos_enu, *home)
    if name == "GLOBAL_POSITION_INT":
        return (tb, _clamp(lat * 1e7, -900000000, 900000000), _clamp(lon * 1e7, -1800000000, 1800000000),
                _clamp(alt * 1e3, -2**31, 2**31 - 1), _clamp(-pos_ned[2] * 1e3, -2**31, 2**31 - 1),
                *(_clamp(c * 100.0, -32768, 32767) for c in vel_ned), _hdg(_euler(*q_ned)[2]))
    assert name == "HIGHRES_IMU"
    acc, mag = (r[i] for r in rows.imu())
    alt = alt if math.isfinite(alt) else home[2]
    press = 1013.25 * (1 - 2.25577e-5 * alt) ** 5.25588 if alt < 40000 else 0.0
    return (int(t_s * 1e6), *acc, *rates, *mag, press, 0.0, alt, 15.0 - 0.0065 * alt, 0x1BFF)


def reference_frame(name, rows, i, t_s, seq, sysid, compid):
    """pymavlink's frame of the reference fields, or None where struct raises (a float32 overflow)."""
    mav = M.MAVLink(None, sysid, compid)
    mav.seq = seq
    cls = M.mavlink_map[ID[name]]
    try:
        return cls(*reference_fields(name, rows, i, t_s)).pack(mav)
    except (OverflowError, ValueError, TypeError):
        return None


def _random_bank(rng, n):
    bank = FakeBank(n)
    for i in range(n):
        scale = 10.0 ** rng.integers(-3, 4)
        bank.pos[i] = rng.normal(0, 1, 3) * scale * 100
        bank.vel[i] = rng.normal(0, 1, 3) * scale * 10        # some beyond int16 cm/s: clamped
        bank.acc[i] = rng.normal(0, 3, 3)
        q = rng.normal(0, 1, 4)
        bank.quat[i] = q / np.linalg.norm(q)
        bank.rates[i] = rng.normal(0, 2, 3)
    odd = rng.integers(0, n)
    kind = rng.integers(0, 5)
    if kind == 0:
        bank.pos[odd, rng.integers(0, 3)] = math.nan
    elif kind == 1:
        bank.vel[odd, rng.integers(0, 3)] = math.inf
    elif kind == 2:
        bank.rates[odd, rng.integers(0, 3)] = 1e39          # does not fit a float32: the frame fails
    elif kind == 3:
        bank.quat[odd] = (math.nan, 0.0, 0.0, 0.0)
    elif kind == 4:
        bank.pos[odd] = (0.0, 0.0, -1e6)                     # far below home: clamps, pressure formula
    return bank


def test_batched_frames_are_pymavlinks_byte_for_byte_for_every_type_seq_and_crc():
    rng = np.random.default_rng(13)
    names = [M.mavlink_map[k].msgname for k in KINDS]
    assert sorted(names) == sorted(["SYSTEM_TIME", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
                                    "GLOBAL_POSITION_INT", "HIGHRES_IMU"])
    seen_fail = seen_ok = 0
    for trial in range(60):
        n = int(rng.integers(1, 9))
        bank = _random_bank(rng, n)
        eps = [VehicleEndpoint(i, bank, MemoryTransport.pair()[0], HOME, gripper=lambda i, r: None) for i in range(n)]
        t_s = float(rng.choice([0.0, 0.02, 1.234, 59.98, 4294967.5])) + float(rng.integers(0, 1000)) * 0.02
        swarm = SwarmSnapshots.of(bank)
        batch = TelemetryBatch(swarm, t_s)
        groups = []
        for _ in range(int(rng.integers(1, 12))):            # one link's run: 1-8 frames, any types
            i = int(rng.integers(0, n))
            run = [str(rng.choice(names)) for _ in range(int(rng.integers(1, 9)))]
            mav = M.MAVLink(None, int(rng.integers(1, 256)), int(rng.integers(0, 256)))
            seq = int(rng.integers(0, 256))
            g = batch.add(eps[i].encoder, mav, [KINDS[ID[m]] for m in run], seq)
            groups.append((g, run, i, seq, mav.srcSystem, mav.srcComponent))
        batch.run()
        rows = swarm.rows_at(t_s)
        jobs = []
        for g, run, i, seq, sysid, compid in groups:
            frames = batch.frames(g)
            assert len(frames) == len(run)
            for k, (name, ours) in enumerate(zip(run, frames)):
                assert ours == batch.frame(g, k)
                jobs.append((ours, name, i, seq, sysid, compid))
                if ours is not None:                          # a frame that failed uses no number
                    seq = (seq + 1) % 256
        for ours, name, i, seq, sysid, compid in jobs:
            theirs = reference_frame(name, rows, i, t_s, seq, sysid, compid)
            assert ours == theirs, (trial, name, i, ours, theirs)
            if ours is None:
                seen_fail += 1
                continue
            seen_ok += 1
            parsed = M.MAVLink(None).parse_buffer(ours)
            assert len(parsed) == 1 and parsed[0].get_msgId() == ID[name] and parsed[0].get_seq() == seq
            assert message_of(ID[name], ours).pack(_at(seq, sysid, compid)) == ours   # the signed links' object
    assert seen_ok > 500 and seen_fail > 0


def _at(seq, sysid, compid):
    mav = M.MAVLink(None, sysid, compid)
    mav.seq = seq
    return mav


def _swarm(n, seed):
    rng = np.random.default_rng(seed)
    bank = _random_bank(rng, n)
    bank.rates[:] = rng.normal(0, 2, (n, 3))                 # every frame fits
    bank.pos[:] = rng.normal(0, 30, (n, 3))
    pairs = [MemoryTransport.pair() for _ in range(n)]
    eps = [VehicleEndpoint(i, bank, pairs[i][0], HOME, gripper=lambda i, r: None) for i in range(n)]
    return bank, eps, [p[1] for p in pairs]


def test_endpoints_updated_together_send_the_bytes_of_one_by_one():
    """Six vehicles, 3 s at 50 Hz with the estimate moving: one batch per tick for all of them
    gives every link the bytes of six batches of one (heartbeat first, 5 Hz types between)."""
    n = 6
    bank_a, eps_a, far_a = _swarm(n, 5)
    bank_b, eps_b, far_b = _swarm(n, 5)
    got_a, got_b = [b""] * n, [b""] * n
    for k in range(150):
        t = 0.02 * k
        for bank in (bank_a, bank_b):
            bank.pos += 0.01 * bank.vel
            bank.est = type(bank.est)(bank)                   # a new tick: new arrays
        update_endpoints(eps_a, t)
        for ep in eps_b:
            ep.update(t)
        for i in range(n):
            got_a[i] += far_a[i].read()
            got_b[i] += far_b[i].read()
    for i in range(n):
        assert got_a[i] == got_b[i] and len(got_a[i]) > 20000
        msgs = M.MAVLink(None).parse_buffer(got_a[i])
        seqs = [m.get_seq() for m in msgs]
        assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:]))
        assert {m.get_type() for m in msgs} >= {"HEARTBEAT", "ATTITUDE", "HIGHRES_IMU", "GLOBAL_POSITION_INT",
                                                 "SYSTEM_TIME", "SYS_STATUS", "GPS_RAW_INT"}


def test_a_booked_frame_is_made_again_when_a_message_before_it_sent_nothing():
    """ATTITUDE re-enabled after GPS_RAW_INT (so booked behind it) while GPS_RAW_INT is not sent
    (GNSS off): ATTITUDE takes the sequence number GPS_RAW_INT would have had."""
    class Off:
        def gnss_fault(self, i):
            return M.FAILURE_TYPE_OFF

        def gps_raw_int(self, i, fields):
            return None
    bank, eps, far = _swarm(1, 7)
    ep = eps[0]
    ep.failures = Off()
    link = ep.links[0]
    link.streams.set_interval(ID["ATTITUDE"], -1, 0)
    link.streams.set_interval(ID["ATTITUDE"], 200000, 0)     # 5 Hz, now last in the order
    data = b""
    for k in range(20):
        update_endpoints(eps, 0.2 * k)
        data += far[0].read()
    msgs = M.MAVLink(None).parse_buffer(data)
    seqs = [m.get_seq() for m in msgs]
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:]))
    names = [m.get_type() for m in msgs]
    assert "GPS_RAW_INT" not in names and names.count("ATTITUDE") == 20 and ep.stats.handler_errors == 0
    rows = SwarmSnapshots.of(bank).rows_at(0.2 * 19)
    att = [m for m in msgs if m.get_type() == "ATTITUDE"][-1]
    assert att.pack(_at(att.get_seq(), 1, 1)) == reference_frame("ATTITUDE", rows, 0, 0.2 * 19, att.get_seq(), 1, 1)


@pytest.mark.parametrize("name", ["ATTITUDE", "HIGHRES_IMU"])
def test_a_float_that_does_not_fit_is_an_error_and_sends_nothing(name):
    bank, eps, far = _swarm(1, 9)
    bank.rates[0] = (1e39, 0.0, 0.0)
    for k in range(3):
        update_endpoints(eps, 0.02 * k)
    names = {m.get_type() for m in M.MAVLink(None).parse_buffer(far[0].read())}
    assert name not in names and "LOCAL_POSITION_NED" in names
    assert eps[0].stats.handler_errors >= 3 and "float too large" in eps[0].stats.last_error
