# The paper's density sweep (Section "Scalability under Varying 3D Traffic Density"), M = 25.
name: paper-m25
description: "Paper density M = 25, rule-based reasoners, vectorized physics for fast sweeps."
n_uavs: 25
seed: 25
duration_s: 60
sim:
  backend: vectorized
