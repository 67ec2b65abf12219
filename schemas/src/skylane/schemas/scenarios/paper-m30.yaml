# The paper's density sweep (Section "Scalability under Varying 3D Traffic Density"), M = 30.
name: paper-m30
description: "Paper density M = 30, rule-based reasoners, vectorized physics for fast sweeps."
n_uavs: 30
seed: 30
duration_s: 60
sim:
  backend: vectorized
