# Limited vision (Fig. 5D, perception-range case): ten robots on a ring whose LiDAR range
# (2.5 m) only reaches their immediate neighbours, so each robot sees part of the swarm only.
name: limited_vision
description: 10 robots, 5 kg, 2.5 m perception range (each robot sees only its ring neighbours)
frame: ENU
seed: 5
duration_s: 90
world:
  wind: {speed_m_s: 2.0, direction_deg: 90, turbulence: light}
payload: {mass_kg: 5.0, size_m: [0.4, 0.4, 0.25]}
robots:
  count: 10
  ring_radius_m: 3.2          # neighbour spacing 2.0 m, next-but-one 3.8 m (out of range)
  defaults: {cable_length_m: 4.5, perception_range_m: 2.5}
sensors: {lidar_range_m: 2.5}
controller:
  gains: {tau_hor_s: 2.0}      # wind integral (docs/CONTROL.md, "Faults"): 2 m/s wind
goals:
  - {type: lift, altitude_m: 6.0}
  - {type: goto, position_m: [10.0, 0.0, 6.0]}
  - {type: hold, duration_s: 10.0}
  - {type: lower, altitude_m: 0.0}
  - {type: release}
success:
  delivery_tolerance_m: 1.5
