"""Constants both sides of the MAVLink / sensor boundary agree on."""
from __future__ import annotations

# PX4's CONSTANTS_ONE_G: what an autopilot and a companion assume when they add gravity back
# to an accelerometer's specific force. The simulated world's own gravity is a mission value
# (`world.gravity_m_s2`), as the real one is a fact of the place.
STANDARD_GRAVITY_M_S2 = 9.80665

# MAVLink 2 signing timestamps count 10 us ticks from 2015-01-01T00:00:00Z.
MAVLINK_SIGNING_EPOCH_UNIX_S = 1_420_070_400

# The simulated GNSS clock: SYSTEM_TIME = this epoch + simulated time (2025-01-01T00:00:00Z).
# Missions default their `controller.epoch_unix_s` to it, so mission time = simulated time.
SIM_GNSS_EPOCH_UNIX_S = 1_735_689_600

# The reflective tape each robot carries, as a LiDAR sees it: a sphere of this radius around the
# robot centre. The sensor (its driver) and the tracker's centroid correction share it as a real
# robot's driver and tracker share the airframe drawing. Scan points uniformly spread over the
# projected disc lie on average (2/3) * radius in front of the centre, towards the sensor.
REFLECTOR_RADIUS_M = 0.2
