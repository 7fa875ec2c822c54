"""The contracts the simulator (`sim/`) and the flight stack (`flightstack/`) share.

This is the bottom layer: both sides import it (and `mission/`), neither imports the other.
It holds what two real parties agree on without seeing each other's code:

- `wire`        MAVLink 2 frame codec (pymavlink's dialect as the definition, fast pack/scan)
- `crc`         MAVLink's X.25 frame checksum, compiled: the one implementation (codec and batched telemetry)
- `frames`      ENU/NED, FLU/FRD and geodetic conversions: the one place frames change
- `px4_modes`   PX4's custom_mode encoding and mode names as they appear on MAVLink
- `messages`    sensor message types (LiDAR scan, payload detection, load cell) and their wire format
- `transport`   the byte-transport contract and the deterministic in-memory transport
- `constants`   physical and protocol constants (standard gravity, epochs, reflector size)
- `mav_enums`   MAVLink enum values both ends act on (MAV_RESULT, MAV_LANDED_STATE)
- `offboard`    SET_POSITION_TARGET_LOCAL_NED type_mask bits and the masks both ends use
- `signing`     MAVLink 2 signing: keys, replay state per signing stream, verify-before-record
- `jit_cache`   keeps numba's on-disk caches honest for kernels that compile in other modules' helpers

Nothing here knows about the world's truth or a robot's controller.
"""
