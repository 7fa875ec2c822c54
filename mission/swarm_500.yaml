# Scale-up (Movie S7): 500 robots lift one large payload. Sensors are geometric (no ray casts)
# and the recorder batches all robots into single rerun entities.
name: swarm_500
description: 500 robots lift a 500 kg block by 5 m and move it 10 m (geometric sensors)
frame: ENU
seed: 6
duration_s: 60
physics_rate_hz: 500
world:
  wind: {speed_m_s: 2.0, direction_deg: 90, turbulence: none}
# One compact 500 kg block (1 m wide: a single hook at its top centre, as the flight stacks'
# formation design assumes) under the robots' disc (radius 29.1 m). The cables are long enough
# that every design cable leans at most r / L = 0.73 < 0.8 (flightstack.control.design's cap):
# with the former 8 m cables (and a 50-60 m slab with spread anchors) 476 of the 500 designed
# slots were clamped onto one 6.4 m ring, 5,642 slot pairs closer than two prop envelopes, and
# the swarm piled up and flipped at lift (t = 11 s).
payload: {mass_kg: 500.0, size_m: [1.0, 1.0, 0.5]}
robots:
  count: 500
  layout: disc
  spacing_m: 2.2
  defaults: {cable_length_m: 40.0, perception_range_m: 4.0}
# Take-off in OFFBOARD over the armed point, climbing at 2 m/s, then rising at 0.4 m/s until the
# own load cell reads 0.3 of the planned tension (the cables are all 40 m: the search covers
# +-3 %), hold, lift together with the payload reference and hand over to the law after 0.5 m.
# With AUTO.TAKEOFF (27-40 m at 1.5 m/s) the outer robots reached their altitude ~8 s before
# the inner ones and entered the law while their neighbours still climbed, and the lift started
# before the inner cables were taut (docs/PERFORMANCE.md, "Why swarm_500 flipped"). The inner
# robots are pretensioned by ~27 s, hence transport at 30 s.
# The node springs rest on the design hook spacing mapped through each edge's cable lines, and fade
# out towards the 4 m range (docs/CONTROL.md "A disc's node springs"): with one node-layer rest
# length (5.75 m, fitted to the outer ring's stretched nodes) every inner edge (2.3-3.8 m) was
# compressed, the lattice buckled and 322 pairs touched on seed 6 (8 with these two keys, 1 with
# them and session 11's levers below: the paced lift with a short lift-off wait, the warm hand-over,
# the own-cable slot, k_radius and the separation barrier; docs/PERFORMANCE.md "Session 14").
# No taut 40 m cable lets its robot see the payload (the camera's range is 25 m), so whatever reads
# the perceived payload is idle in the air: the load-share integral's payload-altitude anchor, the
# payload-anchored centre, k_radius and the own-cable slot's measurement. Without the anchor the
# swarm's common yield keeps its hand-over value and the payload rides high to the end.
# gains.cable_anchor_share: 0.5 reads the anchor's altitude along each robot's own taut cable; on
# seed 6 it took the payload from ~0.9 to 0.3 m over its reference (delivered 1.89 -> 1.34 m) but the
# outer rings stayed ~1 m out and 4 pairs touched against 1, so it is not set here (docs/CONTROL.md
# "The unseen payload's altitude", docs/PERFORMANCE.md "Session 15 (h/ride)").
controller:
  transport_start_s: 30.0
  gains: {node_rest_map: 1.0, node_edge_fade: 1.0, k_radius: 10.0, k_sep: 30.0, c_sep: 20.0, sep_fraction: 0.85}
  takeoff: {hold_position: true, climb_speed_m_s: 2.0, pretension_fraction: 0.3,
            pretension_cable_range: [0.97, 1.03], pretension_speed_m_s: 0.4, handover_rise_m: 0.5,
            paced_lift_lead_m: 0.3, warm_handover: true, own_cable_slot: true, liftoff_detect_m: 0.5,
            liftoff_wait_max_s: 1.0}
sensors: {mode: geometric, lidar_range_m: 4.0, rate_hz: 10.0}
goals:
  - {type: lift, altitude_m: 5.0}
  - {type: goto, position_m: [10.0, 0.0, 5.0]}
  - {type: hold, duration_s: 5.0}
# Lifted (4 m of the 5 m lift) and moved (delivered: within 2 m of (10, 0, 5) and at rest at the
# end), no contact between healthy robots, no robot down and none tilted past 60 deg (a robot
# flipped in the air hangs on its cable, far from the ground: robots_down alone misses it).
success:
  require_delivery: true
  delivery_tolerance_m: 2.0
  min_altitude_m: 4.0
  allow_collisions: false
  max_tilt_deg: 60.0
report: {rate_hz: 10, plots: true}
