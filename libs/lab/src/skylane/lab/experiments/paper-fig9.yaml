# Fig. 9 of the paper: transport reward (a) and vertical handover probability (b) vs traffic density M,
# for every method. `skylane lab sweep paper-fig9` (add --methods proposed,no-memory,no-meta while the
# learned baselines ddqn-joint / envelope-morl are not registered).
name: paper-fig9
description: >-
  Fig. 9: transport reward and vertical handover probability vs M in {5, 10, 15, 20, 25, 30}, five methods.
  50 episodes per cell by default (the paper used 500: pass --episodes 500). Episodes last 60 s: our choice,
  the paper gives no duration.
base_scenario: paper-m30   # the paper-mX scenarios differ only in M and seed; M and the seed are set per episode
methods: [proposed, no-memory, no-meta, ddqn-joint, envelope-morl]
densities: [5, 10, 15, 20, 25, 30]
episodes: 50
duration_s: 60   # our choice: the paper states no episode duration
seed_base: 0
metrics:
  - transport_reward
  - vertical_handover_probability
  - all_handover_probability
  - collision_rate
  - close_encounters
  - aggregate_rate_gbps
  - avg_data_rate_mbps
  - haps_capacity_violation_pct
  - mission_completion
figures: [fig9a, fig9b]
