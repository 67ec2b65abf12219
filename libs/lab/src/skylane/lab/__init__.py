"""Research on top of the Skylane stack: the in-process deployment, the RL environment, training, and the
evaluation harness (methods, experiments, sweeps, reports). The one package that composes every service;
services never import it (or each other)."""
