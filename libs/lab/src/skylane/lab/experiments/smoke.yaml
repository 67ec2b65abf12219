# A few seconds of every shipped method at two small densities: the tests' experiment and a quick check.
name: smoke
description: "Smoke: 2 s episodes, M = 2 and 3, every shipped method, 2 seeds per cell (20 episodes)."
base_scenario: paper-m5
methods: [proposed, no-memory, no-meta, ddqn-joint, envelope-morl]
densities: [2, 3]
episodes: 2
duration_s: 2
seed_base: 0
warmup:
  episodes: 1
metrics: [transport_reward, avg_data_rate_mbps, collision_rate, haps_capacity_violation_pct]
figures: [fig9a, fig9b]
