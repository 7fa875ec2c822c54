# The paper's robustness claim (Abstract, Results): 94 % success in the field under single-robot
# failure, disconnection (link loss), 25 % payload variation and 40 % cable-length uncertainty,
# in winds up to Beaufort 4. Here (issue 13) every flight has ALL of them at once, drawn by its
# seed (docs/CAMPAIGN.md "The fault Monte Carlo"): one robot's motors fail (all, or one of four)
# during the carry, another robot's link is lost for 1-5 s, every link has loss, latency and
# jitter, payload mass x U(0.75, 1.25) and cable lengths x (1 + U(-0.4, 0.4)) in the world's truth
# only (the robots fly the nominal 5 kg and 3.5 m), Beaufort 4 with light turbulence and two
# gusts, RTK-float GNSS noise with a glitch on a third robot and a perception dropout on a fourth.
# Success = the mission's own strict criteria (delivered within 1.5 m and released, not dropped,
# nobody down, no contact between healthy robots). Reported: success rate with a Wilson 95 %
# interval, per method, per fault kind, and the criterion that failed first.
# methods: omitted = every method the campaign has (swarmlift/campaign/grid.py METHODS);
# `swarmlift campaign --preset faults --methods dissipative` flies one.
# Geometry: the paper's field rigs (3-4.5 m cables, Results "Different/Uncertain Cable Lengths"),
# 3.5 m nominal cables on a 2.0 m ring (the cable 35 deg off vertical, as 2.02 m on 1.2 m). Until
# session 11 this preset flew the reference simulation's 2.02 m cables on a 1.2 m ring
# (docs/results/faults_combined/preset_s11/grid.yaml): with x(1 +- 0.4) unknown cables that ring
# closes to ~0.7 m around the payload, where five 1.04 m prop envelopes cannot fit (docs/CONTROL.md
# "Where contacts come from"); the field geometry is measured in docs/CONTROL.md "The field geometry".
name: faults_ALLnoC
kind: faults
flights: 200                  # in all: ceil(200 / methods) seeds, every method flies each seed
seed: 94
duration_s: 44
factors:
  fault:
    levels:
      - label: combined
        payload_mass_scale: [0.75, 1.25]
        cable_uncertainty_frac: 0.4
        combined_faults:
          motor_failure: {t_s: [15.0, 28.0], all_motors_probability: 0.5}   # the carry: 15 ... 29 s
          link_loss: {t_s: [10.0, 32.0], duration_s: [1.0, 5.0]}
          link_model: {loss: [0.0, 0.1], latency_s: [0.02, 0.1], jitter_s: [0.0, 0.02]}
          gusts: {count: 2, t_s: [10.0, 35.0], duration_s: [2.0, 4.0], amplitude_m_s: 3.0}
          gnss_glitch: {t_s: [10.0, 35.0], duration_s: [1.0, 3.0], failure: wrong}
          perception_dropout: {t_s: [10.0, 35.0], duration_s: [2.0, 5.0]}
base_mission:
  name: faults_base
  description: 5 robots lift 5 kg to 4 m, carry it 12 m east in Beaufort 4, lower it and release it
  frame: ENU
  seed: 0
  duration_s: 44
  world:
    wind: {beaufort: 4, direction_deg: 90, turbulence: light}
  payload: {mass_kg: 5.0, shape: box, size_m: [0.4, 0.4, 0.25]}
  robots:
    count: 5
    ring_radius_m: 2.0         # neighbours 2.35 m apart (prop envelopes touch at 1.04 m)
    defaults: {cable_length_m: 3.5}
  controller: {max_speed_m_s: 1.0, max_accel_m_s2: 0.5, transport_start_s: 9.0,
               offboard_reentry: true, offboard_reentry_fast: true, offboard_reentry_warm: true,   # a robot whose link returns rejoins (field practice)
               # take off in OFFBOARD over the armed point (wind), pretension, lift together (CONTROL.md)
               takeoff: {hold_position: true, pretension_fraction: 0.3, pretension_speed_m_s: 0.4,
                         handover_rise_m: 0.5, paced_lift_lead_m: 0.3, liftoff_wait_max_s: 1.0,
                         warm_handover: true, own_cable_slot: true},
               # handover_rise_m 3.5 m: 10/20 delivered, 0.5 m: 19/20 (seeds 0-19, 2.02 m / 1.2 m); paced lift, warm
               # hand-over, own-cable slot: the combined take-off levers (pwo_full, RESULTS.md, session 9);
               # liftoff_wait_max_s 1.0: each robot re-times its reference on its own camera's lift-off
               # (noisier at 3.5 m): the 4 s cap let the references drift 2-7 s apart (field_geometry slices)
               # tau_hor_s: wind integral for Beaufort 4; k_sep, c_sep, sep_fraction: the damped
               # separation barrier from 0.95 x the design spacing (2.35 m here: from 2.23 m); follow_speed_m_s: a neighbour
               # 0.5-1 m/s off the reference (an autopilot in HOLD) fades out of the node springs.
               # k_bearing and sep_z_weight stay off: measured worse on delivery (docs/CONTROL.md, "Faults").
               # node_drop_floor_m 0.3 (= MIN_DROP_M): a hook sunk to the payload point keeps its node on the
               # layer instead of being dived into the ground (CONTROL.md "After a robot leaves"; robots down
               # on held-out seeds 20-49: 10 -> 5 of 30)
               gains: {tau_hor_s: 2.0, k_sep: 30.0, c_sep: 20.0, sep_fraction: 0.95, follow_speed_m_s: 0.5,
                       node_drop_floor_m: 0.3, node_rate_drop_share: 1.0, yield_climb_m_s: 0.3}}

  goals:
    - {type: lift, altitude_m: 4.0}
    - {type: goto, position_m: [12.0, 0.0, 4.0]}
    - {type: lower, altitude_m: 0.0}
    - {type: release}
  success:
    delivery_tolerance_m: 1.5
  sensors: {gnss_noise_m: 0.05}   # RTK float (fixed: 0.02)
  report: {rate_hz: 10.0, rrd: false, plots: false}
