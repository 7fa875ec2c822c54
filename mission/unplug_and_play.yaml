# "Unplug-and-Play Flying Robots" (Fig. 4E-H): four robots carry 4 kg; at t = 40 s robot 2
# opens its release mechanism and leaves; the other three re-form (near-equilateral triangle)
# and take over its share of the load.
name: unplug_and_play
description: 4 robots, 4 kg, robot 2 releases its cable at 40 s
frame: ENU
seed: 4
duration_s: 100
world:
  wind: {beaufort: 2, direction_deg: 90, turbulence: light}
payload: {mass_kg: 4.0, size_m: [0.35, 0.35, 0.25]}
robots:
  count: 4
  ring_radius_m: 1.4
  defaults: {cable_length_m: 2.5}
goals:
  - {type: lift, altitude_m: 6.0}
  - {type: hold, duration_s: 10.0}
  - {type: goto, position_m: [15.0, 0.0, 6.0]}
  - {type: hold, duration_s: 20.0}
  - {type: lower, altitude_m: 0.0}
  - {type: release}
events:
  - {type: release, t_s: 40.0, robot: 2}
success:
  delivery_tolerance_m: 1.5
