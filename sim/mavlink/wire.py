"""The types the vehicle hand-packs in Python (see protocol/wire.py, the shared codec:
pymavlink's message definitions, one struct.pack and a C CRC per frame, byte-identical to
pymavlink's encoder; signed links use pymavlink itself). The snapshot telemetry (SYSTEM_TIME,
ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, HIGHRES_IMU) is framed
by sim/mavlink/telemetry_kernels.py instead, many links in one compiled call."""
from __future__ import annotations

from pymavlink.dialects.v20 import common as M

from protocol.wire import Packer

PACKERS = {cls.id: Packer(cls) for cls in (
    M.MAVLink_heartbeat_message, M.MAVLink_sys_status_message, M.MAVLink_gps_raw_int_message,
    M.MAVLink_extended_sys_state_message, M.MAVLink_vfr_hud_message, M.MAVLink_command_ack_message)}
