# The paper's representative flight ("Five Flying Robots Cooperative Transport", Fig. 2):
# five robots lift a 5 kg payload to 15 m, carry it ~34 m to a terrace 5 m above the
# take-off point, lower it onto the terrace and release it, in Beaufort 4 wind.
name: five_robots_terrace
description: 5 robots, 5 kg, lift to 15 m, carry 34 m, lower onto a 5 m terrace and release (Beaufort 4)
frame: ENU            # x east, y north, z up, metres from home (on the ground)
seed: 1
duration_s: 180
home: {lat_deg: 39.9817, lon_deg: 116.3462, alt_m: 55.0}
world:
  wind: {beaufort: 4, direction_deg: 90, turbulence: light}
  platforms:
    - {name: terrace, center_xy_m: [36.0, 0.0], size_m: [8.0, 8.0, 5.0]}
payload: {mass_kg: 5.0, shape: box, size_m: [0.4, 0.4, 0.25], start_m: [0.0, 0.0, 0.0]}
robots:
  count: 5
  ring_radius_m: 1.6          # neighbours 1.9 m apart (prop envelopes touch at ~1.0 m)
  defaults: {cable_length_m: 2.5}
controller:
  type: dissipative
  max_speed_m_s: 1.0
  max_accel_m_s2: 0.4
  # tau_hor_s: the wind integral (docs/CONTROL.md, "Faults"): Beaufort 4.
  # unload_inward_ratio, unload_inward_vz_m_s: while the payload hangs and the reference holds
  # its altitude, a robot whose cable unloads below 0.8 of the pull its autopilot has learned is
  # pulled back down by its node spring, not in towards the payload axis: a robot with thrust to
  # spare climbs, and the spring's inward part would run it into its neighbour.
  # docs/CONTROL.md "The inward push on an unloading cable", docs/PX4.md "Missions on PX4"
  gains: {tau_hor_s: 2.0, unload_inward_ratio: 0.8, unload_inward_vz_m_s: 0.1}
goals:
  - {type: lift, altitude_m: 15.0}
  - {type: goto, position_m: [34.0, 0.0, 15.0]}
  - {type: lower, platform: terrace}
  - {type: release}
  - {type: hold, duration_s: 5.0}
success:
  delivery_tolerance_m: 1.5
