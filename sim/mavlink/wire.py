"""The telemetry types the vehicle hand-packs (see protocol/wire.py, the shared codec:
pymavlink's message definitions, one struct.pack and a C CRC per frame, byte-identical to
pymavlink's encoder; signed links use pymavlink itself)."""
from __future__ import annotations

from pymavlink.dialects.v20 import common as M

from protocol.wire import Packer

PACKERS = {cls.id: Packer(cls) for cls in (
    M.MAVLink_heartbeat_message, M.MAVLink_sys_status_message, M.MAVLink_system_time_message,
    M.MAVLink_attitude_message, M.MAVLink_attitude_quaternion_message, M.MAVLink_local_position_ned_message,
    M.MAVLink_global_position_int_message, M.MAVLink_gps_raw_int_message, M.MAVLink_extended_sys_state_message,
    M.MAVLink_highres_imu_message, M.MAVLink_vfr_hud_message, M.MAVLink_command_ack_message)}
