# The paper's robustness claim (Abstract, Results): 94 % success in the field under single-robot
# failure, disconnection (link loss), 25 % payload variation and 40 % cable-length uncertainty,
# in winds up to Beaufort 4. Here: a Monte Carlo over seeds; every flight has Beaufort 4 wind
# with light turbulence and ONE fault case drawn by its seed (robot, time, amount).
# Success = the mission's own criteria (lifted, carried, lowered and released within 1.5 m,
# no collision, no payload drop). Reported: success rate with a Wilson 95 % interval.
name: faults
kind: faults
methods: [dissipative]
repeats: 10
seed: 94
duration_s: 60
factors:
  fault:
    levels:
      - {label: robot_failure, random_fault: {type: motor_failure, t_s: [15.0, 25.0]}}
      - {label: link_loss, random_fault: {type: link_loss, t_s: [15.0, 25.0], duration_s: 3.0}}
      - {label: payload_25pct, payload_mass_scale: [0.75, 1.25]}
      - {label: cable_40pct, cable_uncertainty_frac: 0.2}    # +-20 %: a 40 % spread, like 3 ... 4.5 m
base_mission:
  name: faults_base
  description: 5 robots lift 5 kg to 4 m, carry it 12 m east in Beaufort 4, lower it and release it
  frame: ENU
  seed: 0
  duration_s: 60
  world:
    wind: {beaufort: 4, direction_deg: 90, turbulence: light}
  payload: {mass_kg: 5.0, shape: box, size_m: [0.4, 0.4, 0.25]}
  robots:
    count: 5
    ring_radius_m: 1.2
    defaults: {cable_length_m: 2.02}
  controller: {max_speed_m_s: 1.0, max_accel_m_s2: 0.5, transport_start_s: 9.0,
               offboard_reentry: true,   # a robot whose link returns rejoins (field practice)
               gains: {tau_hor_s: 2.0}}  # wind integral for Beaufort 4 (docs/CONTROL.md, "Faults")
  goals:
    - {type: lift, altitude_m: 4.0}
    - {type: goto, position_m: [12.0, 0.0, 4.0]}
    - {type: lower, altitude_m: 0.0}
    - {type: release}
  success:
    delivery_tolerance_m: 1.5
  report: {rate_hz: 10.0, rrd: false, plots: false}
