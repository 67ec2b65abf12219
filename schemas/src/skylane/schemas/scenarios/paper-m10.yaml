# The paper's density sweep (Section "Scalability under Varying 3D Traffic Density"), M = 10.
name: paper-m10
description: "Paper density M = 10, rule-based reasoners, vectorized physics for fast sweeps."
n_uavs: 10
seed: 10
duration_s: 60
sim:
  backend: vectorized
