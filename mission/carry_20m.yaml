# Full-physics carry test (tests/test_carry_physics.py): 4 robots lift 4 kg to 3 m, carry it
# 20 m east and hold it there, still air.
name: carry_20m
description: 4 robots lift 4 kg to 3 m, carry it 20 m east and hold, still air
frame: ENU
seed: 4
duration_s: 60
world:
  wind: {speed_m_s: 0.0, turbulence: none}
payload: {mass_kg: 4.0, size_m: [0.3, 0.3, 0.2]}
robots:
  count: 4
  ring_radius_m: 1.4
  defaults: {cable_length_m: 2.02}
controller: {max_speed_m_s: 1.6, max_accel_m_s2: 0.5, transport_start_s: 9.0}
goals:
  - {type: lift, altitude_m: 3.0}
  - {type: goto, position_m: [20.0, 0.0, 3.0]}
  - {type: hold, duration_s: 60.0}
success:
  require_delivery: false
  min_altitude_m: 2.0
report: {rate_hz: 10.0, rrd: false, plots: false}
