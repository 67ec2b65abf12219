# Fig. 9 with the learned baselines over three training seeds each: the shipped checkpoints of training
# seeds 0 (ddqn-joint, envelope-morl), 1 and 2 (<method>-s1, <method>-s2), beside the framework. The report
# pools each baseline's seeds (training_seeds.csv / .png, a section of summary.md: CIs over training seeds
# and episodes). `skylane lab sweep paper-fig9-seeds --episodes 20` flies docs/results.md's numbers.
name: paper-fig9-seeds
description: >-
  Fig. 9 with ddqn-joint and envelope-morl flown from three training seeds each (0, 1, 2) and the framework
  for reference, M in {5, 10, 15, 20, 25, 30}. 50 episodes per cell by default; 60 s episodes (our choice,
  the paper gives no duration). The same missions as paper-fig9 (seed_base 0).
base_scenario: paper-m30
methods: [proposed, ddqn-joint, ddqn-joint-s1, ddqn-joint-s2, envelope-morl, envelope-morl-s1, envelope-morl-s2]
densities: [5, 10, 15, 20, 25, 30]
episodes: 50
duration_s: 60   # our choice: the paper states no episode duration
seed_base: 0     # the same missions as paper-fig9
metrics:
  - transport_reward
  - telecom_reward
  - vertical_handover_probability
  - all_handover_probability
  - collision_rate
  - close_encounters
  - aggregate_rate_gbps
  - avg_data_rate_mbps
  - haps_capacity_violation_pct
  - mission_completion
figures: [fig9a, fig9b]
