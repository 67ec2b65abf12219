# Table I of the paper (M = 30): the framework against its two ablations.
name: paper-table1
description: >-
  Table I at M = 30: collision rate, aggregate data rate and HAPS capacity violations for proposed,
  w/o memory and w/o meta-controller. 50 episodes per method by default (the paper used 500); 60 s
  episodes are our choice (the paper gives no duration).
base_scenario: paper-m30
methods: [proposed, no-memory, no-meta]
densities: [30]
episodes: 50
duration_s: 60   # our choice: the paper states no episode duration
seed_base: 0     # the same missions as paper-fig9's M = 30 cells
metrics:
  - collision_rate
  - close_encounters
  - aggregate_rate_gbps
  - avg_data_rate_mbps
  - haps_capacity_violation_pct
  - transport_reward
  - vertical_handover_probability
figures: [table1]
