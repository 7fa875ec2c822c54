# Smallest closed-loop flight (test suite): 3 robots lift 1.5 kg to 2 m and hold it.
name: hover_short
description: 3 robots lift 1.5 kg to 2 m and hold it for 4 s
frame: ENU
seed: 7
duration_s: 22
world:
  wind: {speed_m_s: 0.0, turbulence: none}
payload: {mass_kg: 1.5, size_m: [0.25, 0.25, 0.15]}
robots:
  count: 3
  ring_radius_m: 1.2
  defaults: {cable_length_m: 2.02}
controller: {transport_start_s: 9.0}   # lift starts once every robot is airborne (~7 s)
goals:
  - {type: lift, altitude_m: 2.0}
  - {type: hold, duration_s: 4.0}
success:
  require_delivery: false
  min_altitude_m: 1.5
