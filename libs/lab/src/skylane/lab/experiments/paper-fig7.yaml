# Fig. 7 of the paper: association topologies at M = 4, 7, 10 after the meta-controller's first decisions.
name: paper-fig7
description: >-
  Fig. 7: who serves whom at M = 4 / 7 / 10 (the paper: the HAPS keeps 5 users and offloads 2 / 5 at
  M = 7 / 10). The HAPS decides every haps.period_ticks = 100 ticks (5 s); snapshots after its first three
  decisions (0.5 s, 5.5 s and 10.5 s). 15 s episodes, per-UAV series recorded.
base_scenario: paper-m10
methods: [proposed]
densities: [4, 7, 10]
episodes: 1
duration_s: 15
seed_base: 0
record_uav_series: true
snapshots_s: [0.5, 5.5, 10.5]
metrics: [haps_capacity_violation_pct, avg_data_rate_mbps, aggregate_rate_gbps]
figures: [fig7]
