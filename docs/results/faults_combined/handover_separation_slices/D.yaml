name: faults_D
kind: faults
flights: 200
seed: 94
duration_s: 44
factors:
  fault:
    levels:
    - label: combined
      payload_mass_scale:
      - 0.75
      - 1.25
      cable_uncertainty_frac: 0.4
      combined_faults:
        motor_failure:
          t_s:
          - 15.0
          - 28.0
          all_motors_probability: 0.5
        link_loss:
          t_s:
          - 10.0
          - 32.0
          duration_s:
          - 1.0
          - 5.0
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
        gusts:
          count: 2
          t_s:
          - 10.0
          - 35.0
          duration_s:
          - 2.0
          - 4.0
          amplitude_m_s: 3.0
        gnss_glitch:
          t_s:
          - 10.0
          - 35.0
          duration_s:
          - 1.0
          - 3.0
          failure: wrong
        perception_dropout:
          t_s:
          - 10.0
          - 35.0
          duration_s:
          - 2.0
          - 5.0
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
    takeoff:
      hold_position: true
      pretension_fraction: 0.3
      pretension_speed_m_s: 0.4
      handover_rise_m: 0.5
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
