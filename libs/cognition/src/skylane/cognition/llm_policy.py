"""The LLM backends of both tiers (``ollama`` and ``openai``): prompt, call, validate, retry, fall back.

For every decision: render P = P_stat ⊕ p_dyn ⊕ P_mem, look it up in the response cache (temperature 0
only), else ask the model with the answer schema, parse and validate the text. An invalid answer
(not JSON, schema violation, refusal, truncation) or a failed call (timeout, unreachable, HTTP error)
gets ``max_retries`` bounded retries with the error appended to the prompt; when those fail too, the
rule policy's decision for the same context is used and the outcome is marked ``fallback`` with the
error. The UAV decisions of one LLM tick run concurrently (``max_concurrency`` threads), so a batching
server serves them together. Every outcome carries its prompt and raw answer for LlmExchange logging.
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

import numpy as np

from skylane.schemas import HapsDecision, SemanticDirective
from skylane.schemas.agent_config import LlmConfig

from .answers import AnswerError, AnswerSpec, directive_spec, haps_spec, note_spec
from .policy import HapsContext, HapsPolicy, Outcome, OutcomeKind, ReflectionContext, UavContext, UavPolicy
from .prompting import prompt_set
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
        self._latency: deque[float] = deque(maxlen=keep)

    def record(self, out: Outcome, errors: list[str], lookups: int, calls: int) -> None:
        with self._lock:
            self.kinds[out.kind.value] += 1
            for e in errors:
                self.errors[e.split(":", 1)[0]] += 1
            self.cache_lookups += lookups
            self.model_calls += calls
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
                "cache_hit_rate": cached / self.cache_lookups if self.cache_lookups else 0.0,
                "fallback_rate": self.kinds["fallback"] / n if n else 0.0,
                "latency_s_mean": float(lat.mean()) if lat.size else 0.0,
                "latency_s_p50": float(np.percentile(lat, 50)) if lat.size else 0.0,
                "latency_s_p95": float(np.percentile(lat, 95)) if lat.size else 0.0,
                "errors": dict(self.errors),
            }


class ResponseCache:
    """LRU of validated answers keyed on (model, prompt, options, schema)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._d: OrderedDict[str, tuple[Any, str]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: str) -> tuple[Any, str] | None:
        with self._lock:
            hit = self._d.get(key)
            if hit is not None:
                self._d.move_to_end(key)
            return hit

    def put(self, key: str, value: Any, answer: str) -> None:
        with self._lock:
            self._d[key] = (value, answer)
            self._d.move_to_end(key)
            while len(self._d) > self.size:
                self._d.popitem(last=False)


class LlmEngine:
    """Prompt → validated value with bounded retry, cache and fallback. Shared by both tiers' policies."""

    def __init__(self, cfg: LlmConfig, transport: Transport) -> None:
        self.cfg = cfg
        self.transport = transport
        self.backend = cfg.backend.value
        self.cache = ResponseCache(cfg.cache_size) if cfg.cache and cfg.temperature == 0 else None
        self.prompts = prompt_set(cfg.prompt_version)
        self._opts = json.dumps(
            {k: getattr(cfg, k) for k in ("temperature", "seed", "num_predict", "num_ctx", "ollama_api")}, default=str
        )

    def _key(self, prompt: str, schema: dict) -> str:
        raw = json.dumps([self.cfg.model, prompt, self._opts, schema], sort_keys=True, default=str)
        return hashlib.sha256(raw.encode()).hexdigest()

    def run(self, prompt: str, spec: AnswerSpec[T], fallback: Callable[[], T], stats: OutcomeStats) -> Outcome[T]:
        t0 = time.perf_counter()
        common = {"backend": self.backend, "model": self.cfg.model, "prompt": prompt}
        key = self._key(prompt, spec.schema) if self.cache is not None else None
        if key is not None and (hit := self.cache.get(key)) is not None:
            out = Outcome(
                value=hit[0], kind=OutcomeKind.cached, answer=hit[1], latency_s=time.perf_counter() - t0, **common
            )
            stats.record(out, [], 1, 0)
            return out
        errors: list[str] = []
        answer: str | None = None
        calls = 0
        for attempt in range(1 + self.cfg.max_retries):
            p = prompt if attempt == 0 else prompt + self.prompts.retry(errors[-1])
            calls += 1
            try:
                answer = self.transport.complete(p, spec.schema).text
                value = spec.parse(answer)
            except (LlmCallError, AnswerError) as exc:
                kind = exc.kind if isinstance(exc, LlmCallError) else "invalid"
                errors.append(f"{kind}: {exc}" if kind == "invalid" else str(exc))
                continue
            if key is not None:
                self.cache.put(key, value, answer)
            out = Outcome(
                value=value,
                kind=OutcomeKind.valid if attempt == 0 else OutcomeKind.retried,
                answer=answer,
                error="; ".join(errors) or None,
                latency_s=time.perf_counter() - t0,
                **common,
            )
            stats.record(out, errors, int(key is not None), calls)
            return out
        out = Outcome(
            value=fallback(),
            kind=OutcomeKind.fallback,
            answer=answer,
            error="; ".join(errors)[:2000],
            latency_s=time.perf_counter() - t0,
            **common,
        )
        stats.record(out, errors, int(key is not None), calls)
        return out

    def close(self) -> None:
        self.transport.close()


class _LlmPolicyBase:
    def __init__(self, cfg: LlmConfig, transport: Transport) -> None:
        self.cfg = cfg
        self.engine = LlmEngine(cfg, transport)
        self.label = f"{cfg.backend.value}:{cfg.model}"
        self._decide = OutcomeStats()
        self._reflect = OutcomeStats()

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

    def __init__(self, cfg: LlmConfig, transport: Transport, fallback: UavPolicy) -> None:
        super().__init__(cfg, transport)
        self.fallback = fallback
        self.spec = directive_spec(cfg.rationale_max_chars)
        self._pool = ThreadPoolExecutor(max_workers=cfg.max_concurrency, thread_name_prefix="llm-uav")

    def prompt(self, ctx: UavContext) -> str:
        return self.engine.prompts.uav(ctx, self.spec.schema)

    def _one(self, ctx: UavContext) -> Outcome[SemanticDirective]:
        return self.engine.run(self.prompt(ctx), self.spec, lambda: self.fallback.decide([ctx])[0].value, self._decide)

    def decide(self, contexts: list[UavContext]) -> list[Outcome[SemanticDirective]]:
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

    def __init__(self, cfg: LlmConfig, transport: Transport, fallback: HapsPolicy) -> None:
        super().__init__(cfg, transport)
        self.fallback = fallback

    def prompt(self, ctx: HapsContext) -> str:
        return self.engine.prompts.haps(ctx, haps_spec(ctx.observation, self.cfg.rationale_max_chars).schema)

    def decide(self, context: HapsContext) -> Outcome[HapsDecision]:
        spec = haps_spec(context.observation, self.cfg.rationale_max_chars)
        prompt = self.engine.prompts.haps(context, spec.schema)
        return self.engine.run(prompt, spec, lambda: self.fallback.decide(context).value, self._decide)

    def reflect(self, context: ReflectionContext) -> Outcome[str]:
        return self._reflect_with(context, self.fallback.reflect)
