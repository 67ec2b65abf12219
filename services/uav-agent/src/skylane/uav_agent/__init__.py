"""skylane.uav_agent: UAV edge agents (a pool per process): directive, motion decoder, DDQN handover, reflection."""
