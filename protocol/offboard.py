"""SET_POSITION_TARGET_LOCAL_NED's type_mask (MAVLink POSITION_TARGET_TYPEMASK) as PX4's
multicopter offboard mode reads it: a set bit means "ignore this field". The companion builds the
mask from the fields it fills; the vehicle turns the ignored fields into "not set".

Common masks: 3576 position only, 3527 velocity only, 3135 acceleration only, 3520 position +
velocity, 2048 position + velocity + acceleration + yaw.
"""
from __future__ import annotations

IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SET = 512            # afx..afz are a force: PX4 multicopters refuse it
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048

# per-component bits of the three NED groups, in field order (x..z, vx..vz, afx..afz)
POSITION_BITS = (IGNORE_X, IGNORE_Y, IGNORE_Z)
VELOCITY_BITS = (IGNORE_VX, IGNORE_VY, IGNORE_VZ)
ACCELERATION_BITS = (IGNORE_AX, IGNORE_AY, IGNORE_AZ)
IGNORE_POSITION = IGNORE_X | IGNORE_Y | IGNORE_Z            # 7
IGNORE_VELOCITY = IGNORE_VX | IGNORE_VY | IGNORE_VZ         # 56
IGNORE_ACCELERATION = IGNORE_AX | IGNORE_AY | IGNORE_AZ     # 448

POSITION_ONLY = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE   # 3576
VELOCITY_ONLY = IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE   # 3527
ACCELERATION_ONLY = IGNORE_POSITION | IGNORE_VELOCITY | IGNORE_YAW | IGNORE_YAW_RATE   # 3135
