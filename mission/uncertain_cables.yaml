# "Flying Robots with Different/Uncertain Cable Lengths" (Fig. 3): four robots with cables of
# 3, 3.5, 4 and 4.5 m carry 4 kg; every cable must stay taut after lift-off.
name: uncertain_cables
description: 4 robots, 4 kg, cables 3 / 3.5 / 4 / 4.5 m
frame: ENU
seed: 2
duration_s: 90
world:
  wind: {beaufort: 2, direction_deg: 45, turbulence: light}
payload: {mass_kg: 4.0, size_m: [0.35, 0.35, 0.25]}
robots:
  # each robot is told its own cable (the operator knows it); of the others it knows only the
  # swarm's nominal, the mean length (Mission.robot_view)
  defaults: {cable_length_m: 3.75}
  list:
    - {cable_length_m: 3.0, start_m: [1.8, 0.0, 0.0]}
    - {cable_length_m: 3.5, start_m: [0.0, 2.1, 0.0]}
    - {cable_length_m: 4.0, start_m: [-2.4, 0.0, 0.0]}
    - {cable_length_m: 4.5, start_m: [0.0, -2.7, 0.0]}
goals:
  - {type: lift, altitude_m: 6.0}
  - {type: goto, position_m: [12.0, 0.0, 6.0]}
  - {type: hold, duration_s: 10.0}
  - {type: lower, altitude_m: 0.0}
  - {type: release}
success:
  delivery_tolerance_m: 1.5
