# The embedded default (make demo): M = 10, 60 s of flight, lockstep, rule-based reasoners at both tiers.
name: default
description: "Paper setup, M = 10, mixed traffic (both directions, a crossing flow, altitude changes), rule-based reasoners (no LLM), PyBullet physics, lockstep."
n_uavs: 10
seed: 7
duration_s: 60
mode: lockstep
sim:
  traffic: mixed  # heterogeneous missions (sim.traffic; docs/metrics.md "Traffic")
