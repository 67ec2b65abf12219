"""Build a tier's policy from its :class:`~skylane.schemas.LlmConfig`.

``rule`` → the deterministic reasoners (:mod:`skylane.cognition.rule`); ``ollama`` / ``openai`` → the LLM
backends (:mod:`skylane.cognition.llm_policy`) with the rule policy as their safe fallback: when an
answer is invalid twice, late or unreachable, the rule decision for that context is used (kind
``fallback``). Imports are lazy so a rule-only deployment never loads an HTTP client.
"""

from __future__ import annotations

from skylane.schemas import BackendKind, LlmConfig

from .policy import HapsPolicy, UavPolicy


def make_uav_policy(cfg: LlmConfig, *, fallback: UavPolicy | None = None) -> UavPolicy:
    from .rule import RuleUavPolicy

    if cfg.backend is BackendKind.rule:
        return RuleUavPolicy()
    from .llm_policy import LlmUavPolicy
    from .transport import make_transport

    return LlmUavPolicy(cfg, make_transport(cfg), fallback or RuleUavPolicy())


def make_haps_policy(cfg: LlmConfig, *, fallback: HapsPolicy | None = None) -> HapsPolicy:
    from .rule import RuleHapsPolicy

    if cfg.backend is BackendKind.rule:
        return RuleHapsPolicy()
    from .llm_policy import LlmHapsPolicy
    from .transport import make_transport

    return LlmHapsPolicy(cfg, make_transport(cfg), fallback or RuleHapsPolicy())
