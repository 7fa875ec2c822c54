# A robot joins mid-flight (issue 4: "a joining robot attaches and the formation finds a new
# equilibrium"; tests/test_carry_physics.py). Four robots take off; robot 4's cable is not hooked
# (its gripper is open), so robots 1-3 lift the 4 kg alone. At 30 s robot 4's cable is hooked
# (`join`) and the four share the load. Still air.
name: join_midflight
description: 3 robots lift 4 kg, a fourth robot hooks on at 30 s and the four share the load
frame: ENU
seed: 7
duration_s: 60
world:
  wind: {speed_m_s: 0.0, turbulence: none}
payload: {mass_kg: 4.0, size_m: [0.3, 0.3, 0.2]}
robots:
  count: 4
  ring_radius_m: 1.4
  defaults: {cable_length_m: 2.02}
  list:
    - {}
    - {}
    - {}
    - {attached: false}
controller: {max_speed_m_s: 1.0, max_accel_m_s2: 0.5, transport_start_s: 9.0}
goals:
  - {type: lift, altitude_m: 3.0}
  - {type: hold, duration_s: 60.0}
events:
  - {type: join, t_s: 30.0, robot: 4}
success:
  require_delivery: false
  min_altitude_m: 2.0
report: {rate_hz: 10.0, rrd: false, plots: false}
