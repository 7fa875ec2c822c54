# "Flying Robots with Different/Uncertain Payload Capacities" (Fig. 4A-D): four robots carry
# 3 kg; robots 2 and 3 carry 0.5 kg counterweights, so their spare thrust is smaller and their
# cable tension ends up lower than that of robots 1 and 4.
name: heterogeneous_capacity
description: 4 robots, 3 kg, robots 2 and 3 with 0.5 kg counterweights
frame: ENU
seed: 3
duration_s: 90
world:
  wind: {beaufort: 2, direction_deg: 0, turbulence: light}
payload: {mass_kg: 3.0, size_m: [0.3, 0.3, 0.2]}
robots:
  defaults: {cable_length_m: 2.5}
  list:
    - {start_m: [1.5, 0.0, 0.0]}
    - {start_m: [0.0, 1.5, 0.0], counterweight_kg: 0.5}
    - {start_m: [-1.5, 0.0, 0.0], counterweight_kg: 0.5}
    - {start_m: [0.0, -1.5, 0.0]}
goals:
  - {type: lift, altitude_m: 6.0}
  - {type: goto, position_m: [12.0, 6.0, 6.0]}
  - {type: hold, duration_s: 15.0}
  - {type: lower, altitude_m: 0.0}
  - {type: release}
success:
  delivery_tolerance_m: 1.5
