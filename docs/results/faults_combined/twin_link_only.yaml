# issue 13, session 6 (h/linkfly): the faults base mission with ONLY the link model of the combined
# faults (every link loss U(0, 10 %), latency U(20, 100) ms, jitter U(0, 20) ms), seeds 94/fault/combined/0-4
# (the same run seeds as the twins beside it). Runs: twin_link_only_{before,after}_runs.csv; docs/LINKS.md.
name: linkfly_link_only
kind: faults
seed: 94
duration_s: 44
factors:
  fault:
    levels:
    - label: combined
      combined_faults:
        link_model:
          loss:
          - 0.0
          - 0.1
          latency_s:
          - 0.02
          - 0.1
          jitter_s:
          - 0.0
          - 0.02
base_mission:
  name: faults_base
  description: 5 robots lift 5 kg to 4 m, carry it 12 m east in Beaufort 4, lower
    it and release it
  frame: ENU
  seed: 0
  duration_s: 44
  world:
    wind:
      beaufort: 4
      direction_deg: 90
      turbulence: light
  payload:
    mass_kg: 5.0
    shape: box
    size_m:
    - 0.4
    - 0.4
    - 0.25
  robots:
    count: 5
    ring_radius_m: 1.2
    defaults:
      cable_length_m: 2.02
  controller:
    max_speed_m_s: 1.0
    max_accel_m_s2: 0.5
    transport_start_s: 9.0
    offboard_reentry: true
    gains:
      tau_hor_s: 2.0
  goals:
  - type: lift
    altitude_m: 4.0
  - type: goto
    position_m:
    - 12.0
    - 0.0
    - 4.0
  - type: lower
    altitude_m: 0.0
  - type: release
  success:
    delivery_tolerance_m: 1.5
  sensors:
    gnss_noise_m: 0.05
  report:
    rate_hz: 10.0
    rrd: false
    plots: false
repeats: 5
methods:
- dissipative
