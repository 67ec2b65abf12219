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


def make_uav_policy(
    cfg: LlmConfig,
    *,
    fallback: UavPolicy | None = None,
    preflight: bool = False,
    reward_weights: tuple[float, float, float, float] | None = None,
) -> UavPolicy:
    """``reward_weights``: the scenario's w (``rewards.weights``), by which the rule reasoner (the backend or
    the fallback) compares retrieved cases in its memory-grounded mode; None: RuleUavParams' default."""
    from .rule import RuleUavParams, RuleUavPolicy

    params = RuleUavParams(reward_weights=tuple(reward_weights)) if reward_weights is not None else None
    if cfg.backend is BackendKind.rule:
        return RuleUavPolicy(params)
    from .llm_policy import LlmUavPolicy
    from .transport import make_transport

    return _checked(LlmUavPolicy(cfg, make_transport(cfg), fallback or RuleUavPolicy(params)), preflight)


def make_haps_policy(cfg: LlmConfig, *, fallback: HapsPolicy | None = None, preflight: bool = False) -> HapsPolicy:
    from .rule import RuleHapsPolicy

    if cfg.backend is BackendKind.rule:
        return RuleHapsPolicy()
    from .llm_policy import LlmHapsPolicy
    from .transport import make_transport

    return _checked(LlmHapsPolicy(cfg, make_transport(cfg), fallback or RuleHapsPolicy()), preflight)
