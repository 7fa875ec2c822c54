# Scale-up (Movie S7): 500 robots lift one large payload. Sensors are geometric (no ray casts)
# and the recorder batches all robots into single rerun entities.
name: swarm_500
description: 500 robots lift a 500 kg block by 5 m and move it 10 m (geometric sensors)
frame: ENU
seed: 6
duration_s: 60
physics_rate_hz: 500
world:
  wind: {speed_m_s: 2.0, direction_deg: 90, turbulence: none}
# One compact 500 kg block (1 m wide: a single hook at its top centre, as the flight stacks'
# formation design assumes) under the robots' disc (radius 29.1 m). The cables are long enough
# that every design cable leans at most r / L = 0.73 < 0.8 (flightstack.control.design's cap):
# with the former 8 m cables (and a 50-60 m slab with spread anchors) 476 of the 500 designed
# slots were clamped onto one 6.4 m ring, 5,642 slot pairs closer than two prop envelopes, and
# the swarm piled up and flipped at lift (t = 11 s). Take-off climbs to 27-40 m, hence the later
# transport start.
payload: {mass_kg: 500.0, size_m: [1.0, 1.0, 0.5]}
robots:
  count: 500
  layout: disc
  spacing_m: 2.2
  defaults: {cable_length_m: 40.0, perception_range_m: 4.0}
controller: {transport_start_s: 25.0}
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
