# The paper's Fig. 5 benchmark (Results, "Simulation benchmark"): 10 robots, mean cable 2.02 m,
# the dissipative controller against the formation-based and payload-leader baselines.
# One factor varies at a time; the others stay at the base mission's values (cables all
# 2.02 m, full airframe capability, 5 kg, 8 m perception). Knobs: docs/CAMPAIGN.md.
# Quick variant: the extreme levels of each factor, 1 repeat: 4 x 2 x 3 = 24 flights.
name: fig5_quick
kind: benchmark
methods: [dissipative, formation, payload_leader]
repeats: 1
seed: 2025
duration_s: 30            # simulated seconds per flight: lift to 3 m, then 10 m east
paper_ratio: {capability: 0.20, cable_uncertainty: 0.68, perception: 0.555, load: 0.219}
factors:
  cable_uncertainty:      # Fig. 5A: cable length = 2.02 m + U(-a, a)
    levels:
      - {label: "0", cable_uncertainty_m: 0.0}
      - {label: "U(-1.01,1.01)", cable_uncertainty_m: 1.01}
  capability:             # Fig. 5B: spare lift per robot U(lo, hi) N -> robots[k].thrust_scale
    levels:               # same mean (15 N), growing heterogeneity up to the paper's U(11, 19)
      - {label: "15N", capability_n: [15.0, 15.0]}
      - {label: "U(11,19)", capability_n: [11.0, 19.0]}
  load:                   # Fig. 5C
    levels:
      - {label: "3kg", payload_mass_kg: 3.0}
      - {label: "8kg", payload_mass_kg: 8.0}
  perception:             # Fig. 5D: neighbour perception range (LiDAR range and robots' perception_range_m)
    levels:
      - {label: "0.5m", perception_range_m: 0.5}
      - {label: "8m", perception_range_m: 8.0}
base_mission_file: fig5_base.yaml
