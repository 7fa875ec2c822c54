# Scale-up (Movie S7): 500 robots lift one large payload. Sensors are geometric (no ray casts)
# and the recorder batches all robots into single rerun entities.
name: swarm_500
description: 500 robots lift a 500 kg slab by 5 m and move it 10 m (geometric sensors)
frame: ENU
seed: 6
duration_s: 45
physics_rate_hz: 500
world:
  wind: {speed_m_s: 2.0, direction_deg: 90, turbulence: none}
# The slab covers the robots' whole disc (radius 29.1 m; the farthest start is 1.05 m inside its
# edge): every robot starts standing on its top, clear of the edge (a 50 m slab left 58 robots on
# the ground and 8 astride the edge, of which 2 balanced on it tipped over at take-off), and every
# cable is anchored on the top face right under its robot's start.
payload: {mass_kg: 500.0, size_m: [60.0, 60.0, 0.3]}
robots:
  count: 500
  layout: disc
  spacing_m: 2.2
  defaults: {cable_length_m: 8.0, perception_range_m: 4.0}
controller: {transport_start_s: 10.0}
sensors: {mode: geometric, lidar_range_m: 4.0, rate_hz: 10.0}
goals:
  - {type: lift, altitude_m: 5.0}
  - {type: goto, position_m: [10.0, 0.0, 5.0]}
  - {type: hold, duration_s: 5.0}
success:
  require_delivery: false
  min_altitude_m: 3.0
  allow_collisions: true
report: {rate_hz: 10, plots: true}
