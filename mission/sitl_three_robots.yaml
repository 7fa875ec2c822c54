# Real-time process test (tests/test_agent_processes.py): `swarmlift sitl` plus three
# `swarmlift agent` processes carry 1 kg 3 m east and set it down. Made cheap for a loaded
# machine: 200 Hz physics / 100 Hz autopilot (three taut 2.02 m cables on 1 kg: omega dt = 0.96
# by sim.world's bound, just under its 1.0 warning; 0.77 for the vertical mode), geometric
# sensors at 25 Hz, a short and slow carry.
name: sitl_three_robots
description: 3 robots (one process each) lift 1 kg to 1.5 m, carry it 3 m east and set it down
frame: ENU
seed: 11
duration_s: 26
physics_rate_hz: 200
autopilot_rate_hz: 100
world:
  wind: {speed_m_s: 0.0, turbulence: none}
payload: {mass_kg: 1.0, size_m: [0.25, 0.25, 0.15]}
robots:
  count: 3
  ring_radius_m: 1.2
  defaults: {cable_length_m: 2.02}
controller: {max_speed_m_s: 1.0, max_accel_m_s2: 0.5, transport_start_s: 8.0}
sensors: {mode: geometric, rate_hz: 25}   # half the control rate: frames cost the sim and the stacks
goals:
  - {type: lift, altitude_m: 1.5}
  - {type: goto, position_m: [3.0, 0.0, 1.5]}
  - {type: lower, altitude_m: 0.0}
success:
  delivery_tolerance_m: 0.5
report: {rrd: false, plots: false}
