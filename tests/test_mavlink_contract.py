"""The MAVLink contract both ends share (protocol.offboard, protocol.mav_enums) has MAVLink's
numbers (pymavlink's common dialect), both ends use it, and the vehicle's telemetry tables cover
every message it claims to stream."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.link.pymavlink_link import setpoint_type_mask
from protocol import mav_enums, offboard
from sim.autopilot.api import CommandResult, LandedState
from sim.mavlink import telemetry
from sim.mavlink.offboard import decode_local_ned_fields
from sim.mavlink.wire import PACKERS


def test_type_mask_bits_are_mavlinks():
    for ours, name in ((offboard.IGNORE_X, "X"), (offboard.IGNORE_Y, "Y"), (offboard.IGNORE_Z, "Z"),
                       (offboard.IGNORE_VX, "VX"), (offboard.IGNORE_VY, "VY"), (offboard.IGNORE_VZ, "VZ"),
                       (offboard.IGNORE_AX, "AX"), (offboard.IGNORE_AY, "AY"), (offboard.IGNORE_AZ, "AZ"),
                       (offboard.FORCE_SET, "FORCE_SET"), (offboard.IGNORE_YAW, "YAW"),
                       (offboard.IGNORE_YAW_RATE, "YAW_RATE")):
        key = f"POSITION_TARGET_TYPEMASK_{name}" + ("" if name == "FORCE_SET" else "_IGNORE")
        assert ours == getattr(M, key), name
    assert (offboard.POSITION_ONLY, offboard.VELOCITY_ONLY, offboard.ACCELERATION_ONLY) == (3576, 3527, 3135)
    assert offboard.IGNORE_POSITION | offboard.IGNORE_VELOCITY | offboard.IGNORE_ACCELERATION == 511


@pytest.mark.parametrize("kw, mask", [
    ({"acceleration_m_s2": [0.1, -0.2, 0.3]}, offboard.ACCELERATION_ONLY),
    ({"velocity_m_s": [1.0, 0.0, 0.0]}, offboard.VELOCITY_ONLY),
    ({"position_m": [1.0, 2.0, 3.0]}, offboard.POSITION_ONLY),
])
def test_the_companions_mask_sets_exactly_what_the_vehicle_reads(kw, mask):
    """What the link marks as set, the vehicle decodes as set (and the rest as NaN)."""
    assert setpoint_type_mask(**kw) == mask
    sp, reason = decode_local_ned_fields(M.MAV_FRAME_LOCAL_NED, mask, (1.0,) * 9, 0.0, 0.0)
    assert reason == ""
    groups = {"position_m": sp.position_m, "velocity_m_s": sp.velocity_m_s, "acceleration_m_s2": sp.acceleration_m_s2}
    for name, v in groups.items():
        assert all(math.isfinite(c) for c in v) == (name in kw), name
    assert math.isnan(sp.yaw_rad) and math.isnan(sp.yaw_rate_rad_s)


def test_mav_enums_are_mavlinks_and_the_autopilots():
    for r in mav_enums.MavResult:
        # MAV_RESULT_CANCELLED (6, common.xml since 2021) is newer than the installed pymavlink dialect
        spec = getattr(M, f"MAV_RESULT_{r.name}", 6 if r.name == "CANCELLED" else None)
        assert r == spec == CommandResult[r.name]
    for s in mav_enums.MavLandedState:
        assert s == getattr(M, f"MAV_LANDED_STATE_{s.name}") == LandedState[s.name]
    assert [mav_enums.landed_state_name(v) for v in (0, 2, 4, 5, -1)] == \
        ["UNDEFINED", "IN_AIR", "LANDING", "UNDEFINED", "UNDEFINED"]
    assert mav_enums.ARM_FORCE_MAGIC == 21196


def test_every_streamable_message_has_one_encoder():
    streamable = set(telemetry.NAME)
    assert len(streamable) == 15 and streamable == {cls.id for cls in telemetry._STREAMABLE}
    packed = set(telemetry.PACKED_FIELDS) | {telemetry.ID["SYS_STATUS"]}
    assert packed == set(PACKERS) & streamable                  # hand-packed types: field encoders
    compiled = set(telemetry.KINDS)                             # framed in one compiled call per tick
    assert not packed & compiled and not compiled & set(telemetry._OBJECT_MESSAGES) and compiled <= streamable
    assert packed | compiled | set(telemetry._OBJECT_MESSAGES) == streamable and not packed & set(telemetry._OBJECT_MESSAGES)
