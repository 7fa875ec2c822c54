# Base mission of the Fig. 5 grids (fig5.yaml, fig5_quick.yaml); levels override it.
# Geometry: 10 robots on a 1.9 m ring = 1.17 m between neighbours, clear of the 1.04 m that two
# prop envelopes need (urdf/quadrotor.yaml collision_radius_m 0.52); the 2.02 m cables then
# leave the robots ~1 m above the payload's anchors (flat cables, ~60 deg from vertical).
# Capability is a HARD cap: load_thrust_fraction 1.0 makes a robot's capability C (N) the cable
# force it can carry at full throttle (max thrust = own weight + C), so a robot asked for more
# saturates (thrust_saturated_fraction in runs.csv). The base airframe has C = 88 - 25.5 = 62.5 N.
name: fig5_base
description: 10 robots lift 5 kg to 3 m, carry it 10 m east (the reference's step to p00 = [10, 0, h0]) and hold
frame: ENU
seed: 0
duration_s: 32
world:
  wind: {speed_m_s: 0.0, turbulence: none}
payload: {mass_kg: 5.0, shape: box, size_m: [0.3, 0.3, 0.2]}
robots:
  count: 10
  ring_radius_m: 1.9
  defaults: {cable_length_m: 2.02}
controller:
  max_speed_m_s: 1.0
  max_accel_m_s2: 0.5
  transport_start_s: 9.0
  load_thrust_fraction: 1.0
  # dissipative law on a 10-robot all-to-all ring: weak node-node edges (docs/CONTROL.md,
  # "Ten robots on the Fig. 5 ring"); the other gains keep their defaults
  gains: {k_ij: 0.7, c_ij: 0.4, c_track: 12.0}
  # payload_leader's gains found by the tuning run named in fig5.yaml (same budget per method)
  leader_gains: {k_p: 6.4338, k_d: 6.6671, k_e: 0.1232}
sensors: {lidar_range_m: 8.0}
goals:
  - {type: lift, altitude_m: 3.0}
  - {type: goto, position_m: [10.0, 0.0, 3.0]}
  - {type: hold, duration_s: 30.0}
success:                  # Fig. 5 compares tracking errors; success is recorded but secondary:
  require_delivery: false  # no lower/release goal here
  min_altitude_m: 2.0
  allow_collisions: true   # counted, not fatal
report: {rate_hz: 10.0, rrd: false, plots: false}
