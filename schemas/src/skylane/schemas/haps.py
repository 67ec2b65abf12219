"""HAPS meta-controller: meta-observation and Offload / Recall / Idle directive."""

from __future__ import annotations

from enum import Enum

from pydantic import Field, model_validator

from .agent import LlmExchange, Reflection
from .base import Model, TickMessage, UavId


class HapsUserState(Model):
    uav_id: UavId
    distance_m: float = Field(ge=0)
    weighted_rate_bps: float = Field(ge=0)
    rate_bps: float = Field(ge=0)


class HapsMetaObservation(TickMessage):
    """The paper's o^HAPS_t = [ℓ, C_rem, {d^{m,H}}, {WR^{m,H}}] plus the association profile."""

    load_bps: float = Field(ge=0, description="ℓ: aggregate HAPS load.")
    capacity_bps: float = Field(gt=0, description="C_max.")
    capacity_remaining_bps: float = Field(description="C_rem = C_max − ℓ (negative when violated).")
    haps_users: list[HapsUserState] = Field(description="UAVs currently on the HAPS.")
    distances_m: list[float] = Field(description="d^{m,H} for every UAV m.")
    offloaded: list[UavId] = Field(default_factory=list, description="UAVs offloaded earlier and not recalled.")
    candidate_rates_bps: list[float] = Field(
        default_factory=list, description="Rate each UAV would get on the HAPS if it joined now (for recall decisions)."
    )
    bs_loads: list[int] = Field(default_factory=list, description="UAVs per terrestrial BS.")
    quota_per_node: int = Field(default=5, ge=1)
    n_uavs: int = Field(ge=0)
    sum_weighted_rate_bps: float | None = Field(
        default=None, ge=0, description="Σ_m WR^{m,c} over all UAVs now (R_HAPS's throughput term); None = unknown."
    )
    handover_count_total: int | None = Field(
        default=None, ge=0, description="Handovers of all UAVs since the episode began (R_HAPS's HO term)."
    )


class HapsActionKind(str, Enum):
    offload = "offload"
    recall = "recall"
    idle = "idle"


class HapsDirective(TickMessage):
    """Offload(U) forces UAVs in U from the HAPS to a BS; Recall(U) lets offloaded UAVs back; Idle keeps all."""

    action: HapsActionKind
    uav_ids: list[UavId] = Field(default_factory=list)
    rationale: str = Field(default="", max_length=400)
    source: str = Field(default="rule", description="Which backend produced it: rule / ollama / openai / fallback.")
    memory_unavailable: bool = Field(
        default=False,
        description="Decided without memories: the memory request failed or passed its deadline (haps-meta's "
        "memory_timeout_s); counted in metrics.json memory_unavailable.",
    )
    reflections: list[Reflection] = Field(
        default_factory=list,
        description="Reflections made at this decision (on the previous decision's outcome, R_HAPS below "
        "haps.reflection_threshold): the sim counts them (metrics.json reflections.haps) and publishes them on "
        "events/reflection, as a host's in its ActionBatch.",
    )
    exchanges: list[LlmExchange] = Field(
        default_factory=list,
        description="The LLM exchanges of this decision and its reflection (haps.llm.log_prompts): published by "
        "the sim on events/llm.",
    )

    @model_validator(mode="after")
    def _ids_match_action(self) -> HapsDirective:
        if self.action is HapsActionKind.idle and self.uav_ids:
            raise ValueError("action 'idle' takes no uav_ids")
        if self.action is not HapsActionKind.idle and not self.uav_ids:
            raise ValueError(f"action {self.action.value!r} needs at least one uav id")
        return self


class HapsDecision(Model):
    """What a HAPS policy backend must answer (the LLM's structured output schema)."""

    action: HapsActionKind
    uav_ids: list[UavId] = Field(default_factory=list, max_length=64)
    rationale: str = Field(default="", max_length=200)
