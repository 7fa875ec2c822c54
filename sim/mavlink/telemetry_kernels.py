"""The vehicle's snapshot telemetry for many links in one compiled call: fields, MAVLink 2 framing
(header, sequence number, trailing-zero truncation, CRC with CRC_EXTRA: protocol.crc.x25), byte-identical to
`pymavlink`'s `MAVLink.send` of the same message on an unsigned link.

The types are those that read only the tick's NED/FRD rows and the clock (`KINDS`): SYSTEM_TIME
and the 50 Hz ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT and
HIGHRES_IMU. One group is one link's consecutive frames: the robot's row, the link's sequence
number, system and component id, the types in order; each group reads only its own robot's row.
A field that does not fit its float32 (struct's OverflowError) fails its frame (length 0, no
sequence number used), as the encoder's exception did. The scalar helpers (`euler_ned`, `clamp_int`, `heading_cdeg`) are the ones the
Python encoders of the other types call too.
"""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as M

from protocol import crc, frames
from protocol.constants import SIM_GNSS_EPOCH_UNIX_S
from protocol.jit_cache import refresh_if_stale
from protocol.crc import x25
from sim.autopilot.jit import njit

refresh_if_stale(__file__, frames.__file__, crc.__file__)      # enu_to_geodetic_scalars, x25 compiled in

_CLASSES = (M.MAVLink_system_time_message, M.MAVLink_attitude_message, M.MAVLink_attitude_quaternion_message,
            M.MAVLink_local_position_ned_message, M.MAVLink_global_position_int_message,
            M.MAVLink_highres_imu_message)
# msg_id -> kind (the kernel's switch)
KINDS = {cls.id: k for k, cls in enumerate(_CLASSES)}
_MSG_ID = np.array([cls.id for cls in _CLASSES], dtype=np.int64)
_CRC_EXTRA = np.array([cls.crc_extra for cls in _CLASSES], dtype=np.int64)
_SIZE = np.array([cls.unpacker.size for cls in _CLASSES], dtype=np.int64)
SLOT_BYTES = 12 + int(_SIZE.max())              # one job's room in the output buffer
_FRAME_MAGIC = M.PROTOCOL_MARKER_V2
_HIGHRES_FIELDS_UPDATED = 0x1BFF                 # xacc..zmag, abs pressure, pressure alt, temperature
_GNSS_EPOCH_S = float(SIM_GNSS_EPOCH_UNIX_S)


@njit(cache=True)
def _atan2(y, x):
    """math.atan2 as CPython's: a NaN argument gives its positive NaN (libm passes the NaN on)."""
    if math.isnan(x) or math.isnan(y):
        return math.nan
    return math.atan2(y, x)


@njit(cache=True)
def euler_ned(w, x, y, z):
    """(roll, pitch, yaw) ZYX Tait-Bryan angles of q = (w, x, y, z), radians (NaN-safe as
    Python's min/max: a NaN pitch argument reads as 1)."""
    roll = _atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    v = 2 * (w * y - z * x)
    lo = 1.0
    if v < lo:
        lo = v
    hi = -1.0
    if lo > hi:
        hi = lo
    pitch = math.asin(hi)
    yaw = _atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


@njit(cache=True)
def clamp_int(x, lo, hi):
    """round(x) (half to even) clamped to [lo, hi]; NaN -> 0, +-inf -> hi / lo."""
    if not math.isfinite(x):
        if math.isnan(x):
            return 0
        return hi if x > 0 else lo
    r = np.rint(x)
    if r < lo:
        return lo
    if r > hi:
        return hi
    return int(r)


@njit(cache=True)
def heading_cdeg(yaw):
    """Heading in centidegrees 0..35999 (65535: unknown)."""
    if not math.isfinite(yaw):
        return 65535
    return int(np.rint(math.degrees(yaw) * 100)) % 36000


@njit(cache=True)
def _f32(f32, k, x):
    """f32[k] = x as struct's "f"; False when x is finite and does not fit (OverflowError)."""
    y = np.float32(x)
    f32[k] = y
    return not (math.isinf(y) and not math.isinf(x))


@njit(cache=True)
def _payload(kind, i, t_s, pos_enu, pos_ned, vel_ned, q_ned, rates_frd, acc_frd, mag_frd, h_lat, h_lon, h_alt, buf):
    """The payload of one job into buf (zeroed, 8-byte aligned); False if a field overflowed."""
    f32, u32, i32 = buf.view(np.float32), buf.view(np.uint32), buf.view(np.int32)
    i16, u16, u64 = buf.view(np.int16), buf.view(np.uint16), buf.view(np.uint64)
    tb = np.uint32(np.int64(t_s * 1000) & 0xFFFFFFFF)
    ok = True
    if kind == 0:                                    # SYSTEM_TIME <QI
        u64[0] = np.uint64(np.int64(np.rint((_GNSS_EPOCH_S + t_s) * 1e6)))
        u32[2] = tb
    elif kind == 1 or kind == 2:                     # ATTITUDE <Iffffff, ATTITUDE_QUATERNION <Ifffffff4f
        u32[0] = tb
        if kind == 1:
            r, p, y = euler_ned(q_ned[i, 0], q_ned[i, 1], q_ned[i, 2], q_ned[i, 3])
            ok &= _f32(f32, 1, r)
            ok &= _f32(f32, 2, p)
            ok &= _f32(f32, 3, y)
            k = 4
        else:
            for j in range(4):
                ok &= _f32(f32, 1 + j, q_ned[i, j])
            k = 5
        for j in range(3):
            ok &= _f32(f32, k + j, rates_frd[i, j])
    elif kind == 3:                                  # LOCAL_POSITION_NED <Iffffff
        u32[0] = tb
        for j in range(3):
            ok &= _f32(f32, 1 + j, pos_ned[i, j])
            ok &= _f32(f32, 4 + j, vel_ned[i, j])
    elif kind == 4:                                  # GLOBAL_POSITION_INT <IiiiihhhH
        u32[0] = tb
        e, n, u = pos_enu[i, 0], pos_enu[i, 1], pos_enu[i, 2]
        if math.isfinite(e + n + u):
            lat, lon, alt = frames.enu_to_geodetic_scalars(e, n, u, h_lat, h_lon, h_alt)
        else:
            lat = lon = alt = math.nan
        i32[1] = clamp_int(lat * 1e7, -900000000, 900000000)
        i32[2] = clamp_int(lon * 1e7, -1800000000, 1800000000)
        i32[3] = clamp_int(alt * 1e3, -2147483648, 2147483647)
        i32[4] = clamp_int(-pos_ned[i, 2] * 1e3, -2147483648, 2147483647)
        for j in range(3):
            i16[10 + j] = clamp_int(vel_ned[i, j] * 100.0, -32768, 32767)
        _, _, yaw = euler_ned(q_ned[i, 0], q_ned[i, 1], q_ned[i, 2], q_ned[i, 3])
        u16[13] = heading_cdeg(yaw)
    else:                                            # HIGHRES_IMU <QfffffffffffffHB
        u64[0] = np.uint64(np.int64(t_s * 1e6))
        for j in range(3):
            ok &= _f32(f32, 2 + j, acc_frd[i, j])
            ok &= _f32(f32, 5 + j, rates_frd[i, j])
            ok &= _f32(f32, 8 + j, mag_frd[i, j])
        e, n, u = pos_enu[i, 0], pos_enu[i, 1], pos_enu[i, 2]
        alt = h_alt
        if math.isfinite(e + n + u):
            alt = frames.enu_to_geodetic_scalars(e, n, u, h_lat, h_lon, h_alt)[2]
            if not math.isfinite(alt):
                alt = h_alt
        press_hpa = 1013.25 * (1 - 2.25577e-5 * alt) ** 5.25588 if alt < 40000 else 0.0
        ok &= _f32(f32, 11, press_hpa)
        f32[12] = 0.0
        ok &= _f32(f32, 13, alt)
        ok &= _f32(f32, 14, 15.0 - 0.0065 * alt)
        u16[30] = _HIGHRES_FIELDS_UPDATED
        # id (extension, uint8 at byte 62): 0
    return ok


@njit(cache=True)
def encode_frames(groups, kinds, homes, t_s, pos_enu, pos_ned, vel_ned, q_ned, rates_frd, acc_frd, mag_frd,
                  out, lengths):
    """Every group's frames, one after the other into `out` (frame k of the whole batch at
    k * SLOT_BYTES), their lengths into `lengths` (0: a field overflowed: no frame, no sequence
    number used). groups[g] = (robot row, first sequence number, system id, component id, first
    kind in `kinds`, number of frames); homes[g] = the robot's home (lat deg, lon deg, alt m)."""
    buf = np.zeros(64 + 8, dtype=np.uint8)          # 8-byte aligned views of one payload
    for g in range(groups.shape[0]):
        i, seq, sysid, compid, k0, nk = (groups[g, 0], groups[g, 1], groups[g, 2], groups[g, 3],
                                         groups[g, 4], groups[g, 5])
        for f in range(k0, k0 + nk):
            kind = kinds[f]
            buf[:] = 0
            if not _payload(kind, i, t_s, pos_enu, pos_ned, vel_ned, q_ned, rates_frd, acc_frd, mag_frd,
                            homes[g, 0], homes[g, 1], homes[g, 2], buf):
                lengths[f] = 0
                continue
            size = _SIZE[kind]
            plen = size
            while plen > 1 and buf[plen - 1] == 0:   # MAVLink 2 trailing-zero truncation
                plen -= 1
            o = f * SLOT_BYTES
            mid = _MSG_ID[kind]
            out[o] = _FRAME_MAGIC
            out[o + 1] = plen
            out[o + 2] = 0
            out[o + 3] = 0
            out[o + 4] = seq & 0xFF
            out[o + 5] = sysid
            out[o + 6] = compid
            out[o + 7] = mid & 0xFF
            out[o + 8] = (mid >> 8) & 0xFF
            out[o + 9] = (mid >> 16) & 0xFF
            for k in range(plen):
                out[o + 10 + k] = buf[k]
            crc = x25(out, o + 1, o + 10 + plen, _CRC_EXTRA[kind])
            out[o + 10 + plen] = crc & 0xFF
            out[o + 11 + plen] = crc >> 8
            lengths[f] = 12 + plen
            seq += 1
