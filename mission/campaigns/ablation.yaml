# Ablation of the dissipative law's additions (docs/CONTROL.md "What we added"): the paper's law
# (dissipative_paper, no additions), today's law (dissipative, all of them) and today's law with
# each addition off in turn (a method named TYPE-no_ADDITION; docs/CAMPAIGN.md "Methods").
# horizontal_integral and separation are not listed: their gains (tau_hor_s, k_sep) are 0 in this
# base, so switching them off changes nothing. 14 methods x 2 cells x 1 repeat = 28 flights.
name: ablation
kind: benchmark
methods:
  - dissipative_paper
  - dissipative
  - dissipative-no_centre_integral
  - dissipative-no_load_share_integral
  - dissipative-no_tension_admittance
  - dissipative-no_effective_mass
  - dissipative-no_vertical_hold
  - dissipative-no_centre_edge_gains
  - dissipative-no_tension_feedforward
  - dissipative-no_neighbour_hold
  - dissipative-no_member_filter
  - dissipative-no_resting_payload
  - dissipative-no_reference_altitude_nodes
  - dissipative-no_reference_payload_velocity
repeats: 1
seed: 4242
duration_s: 32            # as the Fig. 5 grid: lift to 3 m, 10 m east, hold
factors:
  nominal:                # the Fig. 5 base as it is (5 kg, 2.02 m cables, full capability, 8 m perception)
    levels:
      - {label: nominal}
  capability:             # Fig. 5's harshest capability cell: hard cap U(11, 19) N, a known 6 kg
    levels:
      - {label: "U(11,19)", capability_n: [11.0, 19.0], set: {payload.mass_kg: 6.0}}
base_mission_file: fig5_base.yaml
