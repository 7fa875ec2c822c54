# The paper's Fig. 5 benchmark (Results, "Simulation benchmark"), redesigned so that every
# factor binds (issue 12): 10 robots, nominal cable 2.02 m, the reference's 10 m step, then hold.
# One factor varies at a time; the others stay at the base mission's values (cables all 2.02 m,
# full airframe capability 62.5 N, 5 kg, 8 m perception, still air). Knobs: docs/CAMPAIGN.md.
# Tracking error is taken over the transport window (lift, carry, hold: from transport_start_s).
# 5 factors, 13 levels x 3 methods x 4 repeats = 156 flights (with dissipative_paper: 208).
name: fig5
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
repeats: 4
seed: 2025
duration_s: 32            # 9 s take-off and tensioning, lift to 3 m (~5 s), 10 m east (~12.5 s), hold ~5.5 s
paper_ratio: {capability: 0.20, cable_uncertainty: 0.68, perception: 0.555, load: 0.219}
factors:
  cable_uncertainty:      # Fig. 5A: cable length = 2.02 m + U(-a, a); the robots fly the nominal 2.02 m
    levels:
      - {label: "0"}      # the base layout (no knob: a cable knob re-lays the ring to 0.85 x each cable)
      - {label: "U(-0.5,0.5)", cable_uncertainty_m: 0.5}
      - {label: "U(-1.01,1.01)", cable_uncertainty_m: 1.01}
  capability:             # Fig. 5B: hard cap C ~ U(lo, hi) N per robot (unknown to the robots: they are
    levels:               # told the airframe's full capability), at a known 6 kg (near capacity: ~12 N of
                          # cable tension each), same mean, growing heterogeneity
      - {label: "15N", capability_n: [15.0, 15.0], set: {payload.mass_kg: 6.0}}
      - {label: "U(13,17)", capability_n: [13.0, 17.0], set: {payload.mass_kg: 6.0}}
      - {label: "U(11,19)", capability_n: [11.0, 19.0], set: {payload.mass_kg: 6.0}}
  load:                   # Fig. 5C: true mass 3/5/7 kg, the robots are told the base's 5 kg; with the
                          # paper's heterogeneous capability U(11, 19) N
    levels:
      - {label: "3kg", payload_mass_kg: 3.0, capability_n: [11.0, 19.0]}
      - {label: "5kg", payload_mass_kg: 5.0, capability_n: [11.0, 19.0]}
      - {label: "7kg", payload_mass_kg: 7.0, capability_n: [11.0, 19.0]}
  perception:             # Fig. 5D: neighbour range (LiDAR and perception_range_m); neighbours at
    levels:               # 1.17 m (2), 2.23 m (2), 3.07 m (2), 3.61 m (2) and 3.8 m (1)
      - {label: "1.5m", perception_range_m: 1.5}
      - {label: "2.5m", perception_range_m: 2.5}
      - {label: "8m", perception_range_m: 8.0}
  wind:                   # the flight tests' Beaufort 4 with two gusts, across and along the carry;
    levels:               # its still-air twin is cable_uncertainty "0" (the same mission, other seeds)
      - label: "B4+gusts"
        set:
          world.wind: {beaufort: 4, direction_deg: 0.0, turbulence: light,
                       gusts: [{t_s: 16.0, duration_s: 3.0, amplitude_m_s: [0.0, 3.0, 0.0]},
                               {t_s: 24.0, duration_s: 3.0, amplitude_m_s: [2.0, -3.0, 0.0]}]}
base_mission_file: fig5_base.yaml
