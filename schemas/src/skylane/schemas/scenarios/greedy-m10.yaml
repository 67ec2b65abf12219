# Ablation "w/o meta-controller": no HAPS directives, every UAV associates greedily.
name: greedy-m10
description: "Ablation: meta-controller off (greedy association), M = 10."
n_uavs: 10
seed: 10
duration_s: 60
haps:
  enabled: false
channel:
  association_mode: greedy
