# Fig. 5 of the paper: a 20 s case study with 2-3 UAVs, one HAPS and one terrestrial BS.
name: paper-fig5
description: >-
  Fig. 5 case study: 20 s, M = 2 and 3, one HAPS + one TBS (channel.n_bs: 1). Records the per-UAV series
  (attitude, body rates, positions, serving node, SINR, rate). The shipped tele DDQN is trained for B = 4
  BSs and refuses B = 1, so the tele selector here is the labelled greedy one (agents.tele_selector: greedy:
  hand over to the best-SINR node when it beats the serving link by the hysteresis), not a learned one.
base_scenario: paper-m5
overrides:
  channel:
    n_bs: 1
  agents:
    tele_selector: greedy   # not the DDQN: the shipped checkpoint is for B = 4 (see description)
    ddqn_checkpoint: null
methods: [proposed]
densities: [2, 3]
episodes: 1
duration_s: 20
seed_base: 0
record_uav_series: true
metrics: [transport_reward, avg_data_rate_mbps, all_handover_probability, vertical_handover_probability]
figures: [fig5]
