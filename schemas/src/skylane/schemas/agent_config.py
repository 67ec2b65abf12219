"""Agent settings (part of the scenario): backends per tier, memory, DDQN, rewards."""

from __future__ import annotations

from enum import Enum

from pydantic import Field

from .base import Model


class BackendKind(str, Enum):
    rule = "rule"
    ollama = "ollama"
    openai = "openai"


class LlmConfig(Model):
    """One tier's policy backend. ``rule`` needs no model; the others talk to a server."""

    backend: BackendKind = BackendKind.rule
    model: str = Field(default="qwen3.5:9b", description="Model name on the server.")
    base_url: str | None = Field(default=None, description="Server URL; default per backend (Ollama: :11434).")
    api_key_env: str = Field(default="SKYLANE_LLM_API_KEY", description="Environment variable holding the API key.")
    temperature: float = Field(default=0.0, ge=0, le=2)
    seed: int | None = None
    num_predict: int = Field(default=160, ge=1, description="Max generated tokens.")
    num_ctx: int = Field(default=4096, ge=256)
    keep_alive: str = "10m"
    timeout_s: float = Field(default=30.0, gt=0)
    max_concurrency: int = Field(default=8, ge=1)
    cache: bool = True
    log_prompts: bool = True


class TeleSelector(str, Enum):
    ddqn = "ddqn"
    greedy = "greedy"  # hand over to the best-SINR BS when it beats the serving link by the hysteresis
    stay = "stay"


class AgentConfig(Model):
    edge: LlmConfig = Field(default_factory=LlmConfig)
    tele_selector: TeleSelector = TeleSelector.ddqn
    ddqn_checkpoint: str | None = Field(
        default="default", description="'default' = the committed checkpoint; a path; None = untrained."
    )
    ddqn_train: bool = Field(default=False, description="Update the DDQN online during the episode.")
    ddqn_shared: bool = Field(default=True, description="One network for all UAVs of a host (else per UAV).")
    memory: bool = Field(default=True, description="Ablation 'w/o memory prompt' when False.")
    memory_k: int = Field(default=5, ge=1, le=50)
    memory_fresh: bool = Field(default=False, description="Start from empty pools instead of accumulated memory.")
    llm_period_ticks: int = Field(default=20, ge=1, description="T_LLM / T_fast.")
    decision_deadline_s: float = Field(
        default=2.0, gt=0, description="Lockstep: deadline for a host's actions on a plain tick, seconds."
    )
    llm_decision_deadline_s: float = Field(
        default=120.0,
        gt=0,
        description="Lockstep: deadline on LLM/HAPS ticks, when directives are refreshed (model latency), seconds.",
    )


class HapsConfig(Model):
    enabled: bool = Field(default=True, description="False = ablation 'w/o meta-controller' (greedy association).")
    llm: LlmConfig = Field(default_factory=lambda: LlmConfig(model="qwen3.5:122b"))
    period_ticks: int = Field(default=100, ge=1, description="T_HAPS / T_fast.")
    memory: bool = True
    memory_k: int = Field(default=5, ge=1, le=50)
    decision_deadline_s: float = Field(default=120.0, gt=0, description="Lockstep: deadline for a directive, s.")
    reflection_threshold: float = Field(
        default=-10.0, description="R_HAPS below this triggers a reflection (the HAPS tier's ρ_thresh)."
    )


class RewardConfig(Model):
    alpha: tuple[float, float, float] = Field(default=(1.0, 0.1, 0.2), description="α1..α3 of R_tran.")
    rpm_scale: float = Field(default=1e-4, gt=0, description="RPMs are scaled by this before ‖a_mot‖² (documented).")
    rate_scale_bps: float = Field(default=1e6, gt=0, description="R_tele is WR in units of this (Mb/s).")
    rho_crash: float = -100.0
    rho_thresh: float = -10.0
    beta_ho: float = Field(default=1.0, ge=0, description="C_HO severity β.")
    weights: tuple[float, float, float, float] = Field(
        default=(1.0, 1.0, 1.0, 1.0), description="w for the scalarised reward w·R that triggers reflection."
    )
    eta: tuple[float, float, float] = Field(default=(1.0, 50.0, 5.0), description="η1..η3 of R_HAPS.")
