# Short carry (test suite): 3 robots lift 1.5 kg to 3 m, carry it 5 m east, lower it to the
# ground and release it.
name: carry_short
description: 3 robots carry 1.5 kg 5 m east, lower and release it
frame: ENU
seed: 8
duration_s: 50
world:
  wind: {speed_m_s: 1.0, direction_deg: 0, turbulence: none}
payload: {mass_kg: 1.5, size_m: [0.25, 0.25, 0.15]}
robots:
  count: 3
  ring_radius_m: 1.2
  defaults: {cable_length_m: 2.02}
controller: {max_speed_m_s: 1.0, max_accel_m_s2: 0.5, transport_start_s: 9.0}
goals:
  - {type: lift, altitude_m: 3.0}
  - {type: goto, position_m: [5.0, 0.0, 3.0]}
  - {type: lower, altitude_m: 0.0}
  - {type: release}
success:
  delivery_tolerance_m: 1.0
