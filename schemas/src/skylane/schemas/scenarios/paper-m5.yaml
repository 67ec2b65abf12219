# The paper's density sweep (Section "Scalability under Varying 3D Traffic Density"), M = 5.
name: paper-m5
description: "Paper density M = 5, mixed traffic (both directions on shared lanes, a crossing north-south flow, lane and altitude changes), rule-based reasoners, vectorized physics for fast sweeps."
n_uavs: 5
seed: 5
duration_s: 60
sim:
  backend: vectorized
  traffic: mixed  # heterogeneous missions (sim.traffic; docs/metrics.md "Traffic")
