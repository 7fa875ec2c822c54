"""The endpoint's fast paths against the plain ones they replace: an update's frames leave in
greedy datagrams of whole frames, and setpoints decoded from the unpacked fields
(`decode_local_ned_fields`) equal a straightforward decoder, float for float (NaN signs too),
and give the same reasons for refusals."""
from __future__ import annotations

import math
import struct
from typing import Optional

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from protocol.frames import apply_axes
from protocol import frames
from sim.autopilot.api import OffboardSetpoint
from sim.mavlink import offboard
from sim.mavlink.endpoint import VehicleEndpoint
from test_mavlink_endpoint import HOME, FakeBank

M = mavlink


def test_an_updates_frames_leave_in_greedy_datagrams_of_whole_frames():
    """Frames written during one update go out at its end in datagrams of at most 1400 bytes,
    each filled as far as the next whole frame fits (a frame is never split)."""
    class Recorder:
        def __init__(self):
            self.datagrams: list[bytes] = []

        def write(self, data):
            self.datagrams.append(bytes(data))

        def read(self, max_bytes=None):
            return b""

    tr = Recorder()
    ep = VehicleEndpoint(0, FakeBank(1), tr, HOME)
    for k in range(40):                                   # ~2.6 kB of STATUSTEXT in one update
        ep.statustext(M.MAV_SEVERITY_INFO, f"message {k:02d} " + "x" * 30)
    ep.update(0.0)
    texts, firsts = [], []
    for d in tr.datagrams:
        mav = M.MAVLink(None)
        msgs = mav.parse_buffer(d) or []
        assert len(d) <= 1400 and mav.buf_len() == 0 and msgs          # whole frames only
        firsts.append(len(msgs[0].get_msgbuf()))
        texts += [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert len(tr.datagrams) >= 2
    assert [len(a) + f > 1400 for a, f in zip(tr.datagrams, firsts[1:])] == [True] * (len(tr.datagrams) - 1)
    assert texts == [f"message {k:02d} " + "x" * 30 for k in range(40)]
    assert ep.stats.tx_messages >= 40 and ep.stats.tx_bytes == sum(map(len, tr.datagrams))


def _reference_decode(frame, mask, raw, yaw_f, yaw_rate_f, heading) -> tuple[Optional[OffboardSetpoint], str]:
    """The decoder as first written (one list comprehension and check after the other), with
    the type_mask bits as numbers (MAVLink POSITION_TARGET_TYPEMASK)."""
    o = offboard
    body_frames = (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_FRD)
    if frame != M.MAV_FRAME_LOCAL_NED and frame not in body_frames:
        return None, f"unsupported frame {frame}"
    if frame in body_frames and (mask & 7 != 7 or heading != heading):
        return None, "body-frame setpoints carry velocity/acceleration only"
    if mask & 512:
        return None, "force setpoints unsupported"
    if mask & 511 == 511:
        return None, "type_mask enables no position, velocity or acceleration"
    lin = [math.nan if (mask >> k) & 1 else float(raw[k]) for k in range(9)]
    if all(c != c for k, c in enumerate(lin) if not (mask >> k) & 1):
        return None, "every enabled field is NaN"
    for name, v, lim in (("position", lin[0:3], o.MAX_POS_M), ("velocity", lin[3:6], o.MAX_VEL_M_S),
                         ("acceleration", lin[6:9], o.MAX_ACC_M_S2)):
        finite = [c for c in v if c == c]
        if any(c in (math.inf, -math.inf) for c in finite) or not sum_sq(finite) <= lim * lim:
            return None, f"absurd {name} {v}"
    yaw = float(yaw_f) if not mask & 1024 else math.nan
    yaw_rate = float(yaw_rate_f) if not mask & 2048 else math.nan
    for name, v, lim in (("yaw", yaw, o.MAX_YAW_RAD), ("yaw rate", yaw_rate, o.MAX_YAW_RATE_RAD_S)):
        if v == v and not abs(v) <= lim:
            return None, f"absurd {name} {v}"
    if frame in body_frames:
        c, s_ = math.cos(heading), math.sin(heading)
        for k in (3, 6):
            f, r = lin[k], lin[k + 1]
            lin[k], lin[k + 1] = c * f - s_ * r, s_ * f + c * r
    enu = [tuple(apply_axes(frames.ENU_NED, lin[k:k + 3])) for k in (0, 3, 6)]
    return OffboardSetpoint(*enu, frames.yaw_ned_to_enu(yaw) if yaw == yaw else math.nan,
                            -yaw_rate if yaw_rate == yaw_rate else math.nan), ""


def sum_sq(v):
    sq = 0.0
    for c in v:
        sq += c * c
    return sq


def _bits(sp: OffboardSetpoint) -> list[str]:
    vals = [*sp.position_m, *sp.velocity_m_s, *sp.acceleration_m_s2, sp.yaw_rad, sp.yaw_rate_rad_s]
    return [struct.pack("<d", v).hex() for v in vals]


def test_setpoint_fields_decode_like_the_plain_decoder():
    """Random frames, masks, headings and values (NaN, +-inf, huge, float32-rounded): the same
    setpoint bit for bit, or the same refusal reason. A few thousand cases cover every mask
    family the autopilot distinguishes (force, no field, body frames, partial NaN)."""
    rng = np.random.default_rng(5)
    specials = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e6, -3e5, 150.0]
    masks = [3135, 2048, 3576, 3527, 1479, 4095, 3135 | 512, 0, 511, 3072]
    frames_ = [M.MAV_FRAME_LOCAL_NED] * 4 + [M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_FRD, M.MAV_FRAME_GLOBAL_INT]
    accepted = refused = 0
    for _ in range(4000):
        mask = int(rng.choice(masks)) if rng.random() < 0.5 else int(rng.integers(0, 4096))
        frame = int(rng.choice(frames_))
        vals = [float(rng.choice(specials)) if rng.random() < 0.15 else float(np.float32(rng.normal(0, 30)))
                for _ in range(11)]
        heading = math.nan if rng.random() < 0.1 else float(rng.uniform(-4, 4))
        got = offboard.decode_local_ned_fields(frame, mask, tuple(vals[:9]), vals[9], vals[10], heading)
        want = _reference_decode(frame, mask, tuple(vals[:9]), vals[9], vals[10], heading)
        assert (got[0] is None) == (want[0] is None) and got[1] == want[1], (frame, mask, vals, heading)
        if want[0] is not None:
            assert _bits(got[0]) == _bits(want[0]), (frame, mask, vals, heading)
            accepted += 1
        else:
            refused += 1
    assert accepted > 500 and refused > 500
