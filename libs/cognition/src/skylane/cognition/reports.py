"""What a tier reports besides its decisions, for both tiers (the UAV edge agents and the HAPS meta-controller).

A decision or a reflection comes back from a policy as an :class:`~skylane.cognition.policy.Outcome`; this
module turns outcomes into the messages the rest of the stack sees, one implementation for both tiers:

* :func:`outcome_source`: the ``source`` a directive or reflection carries (the backend, or ``fallback``);
* :class:`Reports`: the :class:`~skylane.schemas.Reflection` notes and :class:`~skylane.schemas.LlmExchange`
  records (prompt and answer, when the tier's ``log_prompts`` is on) that one call of a tier produced;
  :meth:`Reports.reflect` is the reflection step of Algorithms 1 and 2 (ask the policy for a correction
  note about a bad outcome, keep the note and its exchange).

Both tiers return their reports in their reply to the sim (``ActionBatch``, ``HapsDirective``): the sim
counts them in the episode's metrics and publishes them (``skylane/ep/<episode>/events/reflection`` and
``.../events/llm``), one route to the bus for both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from skylane.schemas import LlmExchange, Reflection

from .policy import Outcome, OutcomeKind, ReflectionContext

#: The longest correction note kept (characters): what a memory record's ``correction`` and a
#: :class:`~skylane.schemas.Reflection`'s ``note`` hold.
NOTE_CHARS = 600


def outcome_source(res: Outcome) -> str:
    """Who produced an outcome, as messages name it: the backend (rule / ollama / openai), or ``fallback``."""
    return "fallback" if res.kind is OutcomeKind.fallback else res.backend


@dataclass
class Reports:
    """The reflections and LLM exchanges of one call of a tier (one tick of a host, one HAPS decision).

    ``log_prompts``: the tier's policy config field of that name (an exchange is kept only when it is on
    and the outcome has a prompt: a rule reasoner's has none).
    """

    episode_id: str
    tier: str
    log_prompts: bool
    reflections: list[Reflection] = field(default_factory=list)
    exchanges: list[LlmExchange] = field(default_factory=list)

    def exchange(self, res: Outcome, agent_id: str, tick: int) -> None:
        """Keep the prompt and answer of ``res`` (when logged)."""
        if not self.log_prompts or res.prompt is None:
            return
        self.exchanges.append(
            LlmExchange(
                episode_id=self.episode_id,
                tick=tick,
                tier=self.tier,
                agent_id=agent_id,
                backend=res.backend,
                model=res.model,
                prompt=res.prompt,
                answer=res.answer or "",
                outcome=res.kind.value,
                latency_s=max(res.latency_s, 0.0),
            )
        )

    def reflect(self, policy, ctx: ReflectionContext) -> str:
        """Ask ``policy`` (a UAV or HAPS policy) for a correction note on ``ctx``; keep the
        :class:`~skylane.schemas.Reflection` and its exchange; return the note (≤ NOTE_CHARS)."""
        res = policy.reflect(ctx)
        note = res.value[:NOTE_CHARS]
        self.reflections.append(
            Reflection(
                episode_id=self.episode_id,
                tick=ctx.tick,
                tier=self.tier,
                agent_id=ctx.agent_id,
                scalar_reward=ctx.scalar_reward,
                note=note,
                source=outcome_source(res),
            )
        )
        self.exchange(res, ctx.agent_id, ctx.tick)
        return note
