"""Build a tier's policy from its :class:`~skylane.schemas.LlmConfig`.

``rule`` → the deterministic reasoners (:mod:`skylane.cognition.rule`); ``ollama`` / ``openai`` → the LLM
backends (:mod:`skylane.cognition.llm_policy`) with the rule policy as their safe fallback: when an
answer is invalid twice, late or unreachable, the rule decision for that context is used (kind
``fallback``). Imports are lazy so a rule-only deployment never loads an HTTP client.

``preflight=True`` (what the agent host and haps-meta use when an episode is assigned) also checks that
the server answers and has the model, and raises
:class:`~skylane.cognition.transport.PreflightError` (a ValueError) saying what to run otherwise: an
episode that names an LLM backend never runs on rule decisions under the LLM's label. Failures later in
the episode stay counted fallbacks.
"""

from __future__ import annotations

from skylane.schemas import BackendKind, LlmConfig

from .policy import HapsPolicy, UavPolicy


def _checked(policy, preflight: bool):
    if preflight:
        try:
            policy.preflight()
        except BaseException:
            policy.close()
            raise
    return policy


def make_uav_policy(cfg: LlmConfig, *, fallback: UavPolicy | None = None, preflight: bool = False) -> UavPolicy:
    from .rule import RuleUavPolicy

    if cfg.backend is BackendKind.rule:
        return RuleUavPolicy()
    from .llm_policy import LlmUavPolicy
    from .transport import make_transport

    return _checked(LlmUavPolicy(cfg, make_transport(cfg), fallback or RuleUavPolicy()), preflight)


def make_haps_policy(cfg: LlmConfig, *, fallback: HapsPolicy | None = None, preflight: bool = False) -> HapsPolicy:
    from .rule import RuleHapsPolicy

    if cfg.backend is BackendKind.rule:
        return RuleHapsPolicy()
    from .llm_policy import LlmHapsPolicy
    from .transport import make_transport

    return _checked(LlmHapsPolicy(cfg, make_transport(cfg), fallback or RuleHapsPolicy()), preflight)
