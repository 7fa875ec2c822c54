# Base mission of the ablation grid (ablation.yaml): the Fig. 5 quick settings as of 2026-12-20, frozen here
# (fig5*.yaml are being redesigned); levels override it.
name: ablation_base
description: 10 robots lift 5 kg to 3 m and carry it 10 m east (the reference's step to p00 = [10, 0, h0])
frame: ENU
seed: 0
duration_s: 30
world:
  wind: {speed_m_s: 0.0, turbulence: none}
payload: {mass_kg: 5.0, shape: box, size_m: [0.3, 0.3, 0.2]}
robots:
  count: 10
  ring_radius_m: 1.6      # neighbour spacing 0.99 m, just clear of the 0.9 m prop envelopes
  defaults: {cable_length_m: 2.02}
controller:
  max_speed_m_s: 1.0
  max_accel_m_s2: 0.5
  transport_start_s: 9.0
  # dissipative law on a 10-robot all-to-all ring: weak node-node edges (docs/CONTROL.md,
  # "Ten robots on the Fig. 5 ring"); the other gains keep their defaults
  gains: {k_ij: 0.7, c_ij: 0.4, c_track: 12.0}
sensors: {lidar_range_m: 8.0}
goals:
  - {type: lift, altitude_m: 3.0}
  - {type: goto, position_m: [10.0, 0.0, 3.0]}
  - {type: hold, duration_s: 30.0}
success:                  # Fig. 5 compares tracking errors; success is recorded but secondary:
  require_delivery: false  # no lower/release goal here
  min_altitude_m: 2.0
  allow_collisions: true   # 0.99 m ring spacing vs 0.9 m prop envelopes: counted, not fatal
report: {rate_hz: 10.0, rrd: false, plots: false}
