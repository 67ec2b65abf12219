# The paper's density sweep (Section "Scalability under Varying 3D Traffic Density"), M = 10.
name: paper-m10
description: "Paper density M = 10, mixed traffic (both directions on shared lanes, a crossing north-south flow, lane and altitude changes), rule-based reasoners, vectorized physics for fast sweeps."
n_uavs: 10
seed: 10
duration_s: 60
sim:
  backend: vectorized
  traffic: mixed  # heterogeneous missions (sim.traffic; docs/metrics.md "Traffic")
