name: a100_M
description: 100-robot analogue of swarm_500 (tools/bench_scale.scale_mission(100), transport 16 s, 46 s), variant base
frame: ENU
seed: 6
duration_s: 46
physics_rate_hz: 500.0
world:
  wind:
    speed_m_s: 2.0
    direction_deg: 90.0
    turbulence: none
payload:
  mass_kg: 100.0
  size_m:
  - 1.0
  - 1.0
  - 0.5
robots:
  count: 100
  layout: disc
  spacing_m: 2.2
  defaults:
    cable_length_m: 18.0
    perception_range_m: 4.0
controller:
  transport_start_s: 16.0
  takeoff:
    hold_position: true
    climb_speed_m_s: 2.0
    pretension_fraction: 0.3
    pretension_cable_range:
    - 0.97
    - 1.03
    pretension_speed_m_s: 0.4
    handover_rise_m: 0.5
  gains:
    node_rest_map: 1.0
sensors:
  mode: geometric
  lidar_range_m: 4.0
  rate_hz: 10.0
goals:
- type: lift
  altitude_m: 5.0
- type: goto
  position_m:
  - 10.0
  - 0.0
  - 5.0
- type: hold
  duration_s: 5.0
success:
  delivery_tolerance_m: 2.0
  require_delivery: true
  allow_collisions: false
  min_altitude_m: 4.0
  max_tilt_deg: 60.0
report:
  rate_hz: 10.0
  plots: true
