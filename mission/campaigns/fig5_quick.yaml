# Quick variant of fig5.yaml (same base mission, same knobs, 1 repeat): the extreme levels of
# each factor, every perception level (neighbours seen must rise with the range), the wind.
# 10 levels x 3 methods = 30 flights (with dissipative_paper: 40). Knobs: docs/CAMPAIGN.md.
name: fig5_quick
kind: benchmark
# Gains: every method tuned with the same budget on seeds disjoint from these (docs/RESULTS.md,
# "Tuning"): python -m swarmlift.campaign.tune --grid mission/campaigns/fig5.yaml --trials 8
# --flights 1 --sim full (trial 0 = the gains below without the tuned ones); dissipative_paper and
# formation kept theirs (trial 0 was best), dissipative and payload_leader fly their best trial
# (payload_leader's in fig5_base.yaml leader_gains).
methods:
  - dissipative_paper
  - {name: dissipative, type: dissipative,
     gains: {k_ij: 0.2218, c_ij: 0.1541, k_i: 10.4011, c_i: 16.1952, f_c: 6.1667, k_track: 29.8549, c_track: 17.2767}}
  - formation
  - payload_leader
repeats: 1
seed: 2025
duration_s: 32
paper_ratio: {capability: 0.20, cable_uncertainty: 0.68, perception: 0.555, load: 0.219}
factors:
  cable_uncertainty:
    levels:
      - {label: "0"}
      - {label: "U(-1.01,1.01)", cable_uncertainty_m: 1.01}
  capability:
    levels:
      - {label: "15N", capability_n: [15.0, 15.0], set: {payload.mass_kg: 6.0}}
      - {label: "U(11,19)", capability_n: [11.0, 19.0], set: {payload.mass_kg: 6.0}}
  load:
    levels:
      - {label: "3kg", payload_mass_kg: 3.0, capability_n: [11.0, 19.0]}
      - {label: "7kg", payload_mass_kg: 7.0, capability_n: [11.0, 19.0]}
  perception:
    levels:
      - {label: "1.5m", perception_range_m: 1.5}
      - {label: "2.5m", perception_range_m: 2.5}
      - {label: "8m", perception_range_m: 8.0}
  wind:
    levels:
      - label: "B4+gusts"
        set:
          world.wind: {beaufort: 4, direction_deg: 0.0, turbulence: light,
                       gusts: [{t_s: 16.0, duration_s: 3.0, amplitude_m_s: [0.0, 3.0, 0.0]},
                               {t_s: 24.0, duration_s: 3.0, amplitude_m_s: [2.0, -3.0, 0.0]}]}
base_mission_file: fig5_base.yaml
