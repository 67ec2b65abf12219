"""The policy interface both tiers decide through, whatever the backend (rule, Ollama, OpenAI-compatible).

A backend receives contexts (the observation, its discretization T(o), and the retrieved memories) and
returns :class:`Outcome` objects that say what was decided *and how* (valid model answer, retried,
fallback, cached, or rule), so the episode metrics can count every kind.
"""

from __future__ import annotations

from enum import Enum
from typing import Generic, Protocol, TypeVar

from pydantic import BaseModel, Field

from skylane.schemas import HapsDecision, HapsMetaObservation, MemoryHit, SemanticDirective, UavObservation

T = TypeVar("T")


class OutcomeKind(str, Enum):
    rule = "rule"  # a deterministic reasoner answered (no model involved)
    valid = "valid"  # the model's first answer validated
    retried = "retried"  # the first answer failed; the bounded retry validated
    fallback = "fallback"  # both failed (invalid, refused, late, unreachable): the safe fallback was used
    cached = "cached"  # identical prompt at temperature 0: served from the response cache


class Outcome(BaseModel, Generic[T]):
    value: T
    kind: OutcomeKind
    backend: str = Field(description="rule / ollama / openai.")
    model: str = ""
    latency_s: float = 0.0
    prompt: str | None = None
    answer: str | None = Field(default=None, description="Raw model text (None for rule).")
    error: str | None = Field(default=None, description="Why the fallback or retry happened.")
    prompt_tokens: int = Field(default=0, description="Prompt tokens of the model calls (all attempts).")
    completion_tokens: int = Field(default=0, description="Generated tokens of the model calls (all attempts).")
    cached_tokens: int = Field(default=0, description="Prompt tokens the server took from its prefix cache.")


class UavContext(BaseModel):
    """What the edge policy sees at an LLM tick."""

    agent_id: str
    tick: int
    observation: UavObservation | None = Field(
        default=None,
        description="The UAV's observation; None when the policy reads only T(o) (``reads_observation`` False): "
        "the host skips building one per UAV on every LLM tick.",
    )
    features: dict[str, str] = Field(description="T(o): categorical features, e.g. {'signal': 'weak', ...}.")
    memories: list[MemoryHit] = Field(default_factory=list)


class HapsContext(BaseModel):
    tick: int
    observation: HapsMetaObservation
    features: dict[str, str]
    memories: list[MemoryHit] = Field(default_factory=list)


class ReflectionContext(BaseModel):
    """A bad outcome to reflect on (w·R < ρ_thresh)."""

    tier: str = Field(description="'uav' or 'haps'.")
    agent_id: str
    tick: int
    features: dict[str, str] = Field(description="T(o) at the decision that went badly.")
    action: str = Field(description="The action taken, as text.")
    reward: list[float]
    scalar_reward: float


class UavPolicy(Protocol):
    label: str
    #: False: ``decide`` reads only the features and memories of a context, so callers may leave its
    #: observation out. A policy without the attribute is given observations.
    reads_observation: bool

    def decide(self, contexts: list[UavContext]) -> list[Outcome[SemanticDirective]]:
        """One directive per context, same order. Backends may serve the list concurrently."""
        ...

    def reflect(self, context: ReflectionContext) -> Outcome[str]:
        """A short correction note about a failed decision."""
        ...


class HapsPolicy(Protocol):
    label: str

    def decide(self, context: HapsContext) -> Outcome[HapsDecision]: ...

    def reflect(self, context: ReflectionContext) -> Outcome[str]: ...
