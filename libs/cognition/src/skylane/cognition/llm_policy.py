"""The LLM backends of both tiers (``ollama`` and ``openai``): prompt, call, validate, retry, fall back.

For every decision: render P = P_stat ⊕ p_dyn ⊕ P_mem, look it up in the response cache (temperature 0
only), else ask the model (through the replay cache when ``LlmConfig.replay`` is on) with the answer
schema, parse and validate the text. An invalid answer (not JSON, schema violation, refusal, truncation)
or a failed call (timeout, unreachable, HTTP error) gets ``max_retries`` bounded retries with the error
appended to the prompt; when those fail too, the rule policy's decision for the same context is used
and the outcome is marked ``fallback`` with the error. The UAV decisions of one LLM tick run
concurrently (``max_concurrency`` threads), so a batching server serves them together. Every outcome
carries its prompt and raw answer for LlmExchange logging, and the token counts the server reported.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

import numpy as np

from skylane.schemas import HapsDecision, SemanticDirective
from skylane.schemas.agent_config import AnswerStyle, LlmConfig, ReplayMode

from . import usage
from .answers import AnswerError, AnswerSpec, directive_spec, haps_spec, intent_spec, note_spec
from .policy import HapsContext, HapsPolicy, Outcome, OutcomeKind, ReflectionContext, UavContext, UavPolicy
from .prompting import prompt_set
from .replay import ReplayCache, ReplayTransport, ResponseCache, exchange_key, options
from .transport import LlmCallError, Transport

T = TypeVar("T")


class OutcomeStats:
    """Counters of one kind of call (decide or reflect). Thread-safe."""

    def __init__(self, keep: int = 10_000) -> None:
        self._lock = threading.Lock()
        self.kinds: Counter[str] = Counter()
        self.errors: Counter[str] = Counter()
        self.cache_lookups = 0
        self.model_calls = 0
        self.replayed = 0
        self.tokens: Counter[str] = Counter()
        self._latency: deque[float] = deque(maxlen=keep)

    def record(self, out: Outcome, errors: list[str], lookups: int, calls: int, replayed: int = 0) -> None:
        with self._lock:
            self.kinds[out.kind.value] += 1
            for e in errors:
                self.errors[e.split(":", 1)[0]] += 1
            self.cache_lookups += lookups
            self.model_calls += calls
            self.replayed += replayed
            self.tokens["prompt_tokens"] += out.prompt_tokens
            self.tokens["completion_tokens"] += out.completion_tokens
            self.tokens["cached_tokens"] += out.cached_tokens
            self._latency.append(out.latency_s)

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            lat = np.asarray(self._latency, dtype=np.float64)
            n = int(sum(self.kinds.values()))
            cached = self.kinds["cached"]
            return {
                "calls": n,
                **{
                    k.value: self.kinds[k.value] for k in (OutcomeKind.valid, OutcomeKind.retried, OutcomeKind.fallback)
                },
                "cached": cached,
                "model_calls": self.model_calls,
                "replayed": self.replayed,
                "cache_hit_rate": cached / self.cache_lookups if self.cache_lookups else 0.0,
                "fallback_rate": self.kinds["fallback"] / n if n else 0.0,
                "latency_s_mean": float(lat.mean()) if lat.size else 0.0,
                "latency_s_p50": float(np.percentile(lat, 50)) if lat.size else 0.0,
                "latency_s_p95": float(np.percentile(lat, 95)) if lat.size else 0.0,
                **{k: self.tokens[k] for k in ("prompt_tokens", "completion_tokens", "cached_tokens")},
                "errors": dict(self.errors),
            }


class LlmEngine:
    """Prompt → validated value with bounded retry, cache and fallback. Shared by both tiers' policies.

    With ``cfg.replay`` on, the transport sits behind a :class:`~skylane.cognition.replay.ReplayTransport`
    of this tier (``tier`` = 'uav' or 'haps'), which records or replays every exchange.
    """

    def __init__(self, cfg: LlmConfig, transport: Transport, tier: str) -> None:
        self.cfg = cfg
        self.tier = tier
        self.replay: ReplayTransport | None = None
        if cfg.replay is not ReplayMode.off:
            self.replay = ReplayTransport(transport, ReplayCache(cfg, tier))
            transport = self.replay
        self.transport = transport
        self.backend = cfg.backend.value
        self.cache = ResponseCache(cfg.cache_size) if cfg.cache and cfg.temperature == 0 else None
        self.prompts = prompt_set(cfg.prompt_version)
        self.prompts.check_style(cfg.answer_style)
        self._opts = options(cfg)

    def _key(self, prompt: str, schema: dict) -> str:
        return exchange_key(self.tier, self.cfg.model, prompt, self._opts, schema)

    def run(self, prompt: str, spec: AnswerSpec[T], fallback: Callable[[], T], stats: OutcomeStats) -> Outcome[T]:
        t0 = time.perf_counter()
        common = {"backend": self.backend, "model": self.cfg.model, "prompt": prompt}
        key = self._key(prompt, spec.schema) if self.cache is not None else None
        if key is not None and (hit := self.cache.get(key)) is not None:
            out = Outcome(
                value=hit[0], kind=OutcomeKind.cached, answer=hit[1], latency_s=time.perf_counter() - t0, **common
            )
            self._record(stats, out, [], 1, 0)
            return out
        errors: list[str] = []
        answer: str | None = None
        calls = replayed = 0
        tokens = {"prompt_tokens": 0, "completion_tokens": 0, "cached_tokens": 0}
        for attempt in range(1 + self.cfg.max_retries):
            p = prompt if attempt == 0 else prompt + self.prompts.retry(errors[-1])
            try:
                c = self.transport.complete(p, spec.schema)
            except LlmCallError as exc:
                calls, replayed = calls + (not exc.replayed), replayed + exc.replayed
                errors.append(str(exc))
                continue
            calls, replayed = calls + (not c.replayed), replayed + c.replayed
            for k in tokens:
                tokens[k] += getattr(c, k)
            answer = c.text
            try:
                value = spec.parse(answer)
            except AnswerError as exc:
                errors.append(f"invalid: {exc}")
                continue
            if key is not None:
                self.cache.put(key, value, answer)
            out = Outcome(
                value=value,
                kind=OutcomeKind.valid if attempt == 0 else OutcomeKind.retried,
                answer=answer,
                error="; ".join(errors) or None,
                latency_s=time.perf_counter() - t0,
                **tokens,
                **common,
            )
            self._record(stats, out, errors, int(key is not None), calls, replayed)
            return out
        out = Outcome(
            value=fallback(),
            kind=OutcomeKind.fallback,
            answer=answer,
            error="; ".join(errors)[:2000],
            latency_s=time.perf_counter() - t0,
            **tokens,
            **common,
        )
        self._record(stats, out, errors, int(key is not None), calls, replayed)
        return out

    def _record(
        self, stats: OutcomeStats, out: Outcome, errors: list[str], lookups: int, calls: int, replayed: int = 0
    ) -> None:
        """Count an outcome in the policy's stats and in this process's usage ledger (skylane.cognition.usage)."""
        stats.record(out, errors, lookups, calls, replayed)
        usage.LEDGER.add(
            self.tier,
            outcomes=1,
            fallbacks=int(out.kind is OutcomeKind.fallback),
            model_calls=calls,
            replayed=replayed,
            prompt_tokens=out.prompt_tokens,
            cached_tokens=out.cached_tokens,
            completion_tokens=out.completion_tokens,
            latency_s=out.latency_s,
        )

    def preflight(self) -> None:
        """PreflightError unless the server answers and has the model (skipped when replaying only)."""
        self.transport.preflight()

    def close(self) -> None:
        self.transport.close()


class _LlmPolicyBase:
    tier = ""

    def __init__(self, cfg: LlmConfig, transport: Transport) -> None:
        self.cfg = cfg
        self.engine = LlmEngine(cfg, transport, self.tier)
        self.label = f"{cfg.backend.value}:{cfg.model}"
        self._decide = OutcomeStats()
        self._reflect = OutcomeStats()

    def preflight(self) -> None:
        """Raise :class:`~skylane.cognition.transport.PreflightError` unless the server answers and has
        the model; the agent host and haps-meta refuse the episode with its message."""
        self.engine.preflight()

    def stats(self) -> dict[str, Any]:
        """Counters for the episode metrics: the decide counters flat, reflections under 'reflect'."""
        return {
            "backend": self.cfg.backend.value,
            "model": self.cfg.model,
            **self._decide.snapshot(),
            "reflect": self._reflect.snapshot(),
        }

    def _reflect_with(
        self, context: ReflectionContext, fallback: Callable[[ReflectionContext], Outcome[str]]
    ) -> Outcome[str]:
        spec = note_spec()
        prompt = self.engine.prompts.reflection(context, spec.schema)
        return self.engine.run(prompt, spec, lambda: fallback(context).value, self._reflect)

    def close(self) -> None:
        self.engine.close()


class LlmUavPolicy(_LlmPolicyBase):
    """The edge tier on an LLM (implements :class:`~skylane.cognition.policy.UavPolicy`)."""

    reads_observation = True  # the prompt states the UAV's numbers (prompting.uav_numbers)
    tier = "uav"

    def __init__(self, cfg: LlmConfig, transport: Transport, fallback: UavPolicy) -> None:
        super().__init__(cfg, transport)
        self.fallback = fallback
        compact = cfg.answer_style is AnswerStyle.compact
        self.spec = intent_spec() if compact else directive_spec(cfg.rationale_max_chars)
        self._pool = ThreadPoolExecutor(max_workers=cfg.max_concurrency, thread_name_prefix="llm-uav")

    def prompt(self, ctx: UavContext) -> str:
        return self.engine.prompts.uav(ctx, self.spec.schema, self.cfg.answer_style)

    def _one(self, ctx: UavContext) -> Outcome[SemanticDirective]:
        return self.engine.run(self.prompt(ctx), self.spec, lambda: self.fallback.decide([ctx])[0].value, self._decide)

    def decide(self, contexts: list[UavContext]) -> list[Outcome[SemanticDirective]]:
        """One LLM tick: up to ``max_concurrency`` requests in flight (size it to the server's slots)."""
        if len(contexts) <= 1 or self.cfg.max_concurrency == 1:
            return [self._one(c) for c in contexts]
        return list(self._pool.map(self._one, contexts))

    def reflect(self, context: ReflectionContext) -> Outcome[str]:
        return self._reflect_with(context, self.fallback.reflect)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        super().close()


class LlmHapsPolicy(_LlmPolicyBase):
    """The HAPS tier on an LLM (implements :class:`~skylane.cognition.policy.HapsPolicy`)."""

    tier = "haps"

    def __init__(self, cfg: LlmConfig, transport: Transport, fallback: HapsPolicy) -> None:
        super().__init__(cfg, transport)
        self.fallback = fallback

    def _spec(self, ctx: HapsContext) -> AnswerSpec[HapsDecision]:
        full = self.cfg.answer_style is AnswerStyle.full
        return haps_spec(ctx.observation, self.cfg.rationale_max_chars, rationale=full)

    def prompt(self, ctx: HapsContext) -> str:
        return self.engine.prompts.haps(ctx, self._spec(ctx).schema)

    def decide(self, context: HapsContext) -> Outcome[HapsDecision]:
        spec = self._spec(context)
        prompt = self.engine.prompts.haps(context, spec.schema)
        return self.engine.run(prompt, spec, lambda: self.fallback.decide(context).value, self._decide)

    def reflect(self, context: ReflectionContext) -> Outcome[str]:
        return self._reflect_with(context, self.fallback.reflect)
