"""The caches of model exchanges: the in-episode LRU and the replay cache on disk.

* :class:`ResponseCache`: identical (model, prompt, options, schema) at temperature 0 inside one policy
  are answered once (``LlmConfig.cache``; outcome kind ``cached``).
* :class:`ReplayCache` + :class:`ReplayTransport`: every exchange with the model (tier, model, prompt and
  its hash, options, schema, answer or error, finish reason, latency, prompt / generated / cached tokens)
  is written to ``LlmConfig.replay_dir`` (``replay = record``), one JSONL file per policy — a policy lives
  for one episode on one host, so two pool workers or Ray tasks never write to the same file. With
  ``replay = replay`` the same episode is answered from those files without any model call (bit-identical
  decisions: same answers, same errors, so the same retries and fallbacks); an exchange that is not
  there raises :class:`ReplayMissError`. ``replay = replay_or_live`` asks the model for a missing
  exchange and records it. Files are read at set-up, sorted by name; the n-th identical request of a
  policy gets the n-th recorded answer (the last one when it was recorded fewer times).
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
import time
import uuid
from collections import Counter, OrderedDict
from pathlib import Path
from typing import Any

from skylane.schemas import LlmConfig, ReplayMode

from .transport import Completion, LlmCallError, Transport

#: Request options that change an answer (with the model, the prompt and the schema).
OPTION_FIELDS = ("temperature", "seed", "num_predict", "num_ctx", "ollama_api", "openai_response_format")


def options(cfg: LlmConfig) -> dict[str, Any]:
    return {k: getattr(cfg, k) for k in OPTION_FIELDS}


def exchange_key(tier: str, model: str, prompt: str, opts: dict[str, Any], schema: dict) -> str:
    raw = json.dumps([tier, model, prompt, opts, schema], sort_keys=True, default=str)
    return hashlib.sha256(raw.encode()).hexdigest()


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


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


class ReplayMissError(RuntimeError):
    """Replay without live calls met an exchange that was never recorded."""


class ReplayCache:
    """The exchanges of one policy (tier) in ``cfg.replay_dir``: index of the recorded ones, file of new ones."""

    def __init__(self, cfg: LlmConfig, tier: str) -> None:
        if cfg.replay is ReplayMode.off or not cfg.replay_dir:
            raise ValueError("ReplayCache needs replay != off and a replay_dir")
        self.cfg = cfg
        self.tier = tier
        self.mode = cfg.replay
        self.dir = Path(cfg.replay_dir)
        self.opts = options(cfg)
        self._index: dict[str, list[dict]] = {}
        self._used: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._fh = None
        self.path: Path | None = None
        self.files_read = 0
        self.replayed = 0
        self.recorded = 0
        if self.mode in (ReplayMode.replay, ReplayMode.replay_or_live):
            self._load()

    def _load(self) -> None:
        if self.mode is ReplayMode.replay and not self.dir.is_dir():
            raise ValueError(
                f"replay cache {str(self.dir)!r} does not exist (LlmConfig.replay_dir): record it first "
                "with replay='record', or use replay='replay_or_live'"
            )
        for f in sorted(self.dir.glob("*.jsonl")) if self.dir.is_dir() else []:
            self.files_read += 1
            with open(f, encoding="utf-8") as fh:
                for n, line in enumerate(fh, 1):
                    if not line.strip():
                        continue
                    try:
                        rec = json.loads(line)
                        self._index.setdefault(rec["key"], []).append(rec)
                    except (ValueError, KeyError, TypeError) as exc:
                        raise ValueError(f"replay cache {f}:{n}: not an exchange record ({exc!r})") from None

    def key(self, prompt: str, schema: dict) -> str:
        return exchange_key(self.tier, self.cfg.model, prompt, self.opts, schema)

    def lookup(self, key: str) -> dict | None:
        with self._lock:
            recs = self._index.get(key)
            if not recs:
                return None
            i = self._used[key]
            self._used[key] += 1
            self.replayed += 1
            return recs[min(i, len(recs) - 1)]

    def miss(self, prompt: str) -> ReplayMissError:
        return ReplayMissError(
            f"replay cache {self.dir}: no recorded answer for this {self.tier} request "
            f"(model {self.cfg.model!r}, prompt sha256 {_sha(prompt)[:16]}, {self.files_read} file(s) read): "
            "record it with replay='record', or allow live calls with replay='replay_or_live'"
        )

    def write(self, key: str, prompt: str, schema: dict, c: Completion | None, err: LlmCallError | None) -> None:
        rec: dict[str, Any] = {
            "key": key,
            "tier": self.tier,
            "backend": self.cfg.backend.value,
            "model": self.cfg.model,
            "prompt_sha256": _sha(prompt),
            "options": self.opts,
            "schema": schema,
            "prompt": prompt,
            "time_unix_s": round(time.time(), 3),
        }
        if c is not None:
            rec |= {
                "answer": c.text,
                "finish_reason": c.finish_reason,
                "latency_s": c.latency_s,
                "prompt_tokens": c.prompt_tokens,
                "completion_tokens": c.completion_tokens,
                "cached_tokens": c.cached_tokens,
            }
        else:
            rec |= {"error": {"kind": err.kind, "message": err.message}, "latency_s": err.latency_s}
        line = json.dumps(rec, sort_keys=True, default=str) + "\n"
        with self._lock:
            if self._fh is None:
                self.dir.mkdir(parents=True, exist_ok=True)
                stamp = time.strftime("%Y%m%dT%H%M%S")
                self.path = self.dir / f"{self.tier}-{stamp}-{os.getpid()}-{uuid.uuid4().hex[:8]}.jsonl"
                self._fh = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 (closed in close())
            self._fh.write(line)
            self._fh.flush()
            self.recorded += 1
            # A replay_or_live policy answers the same request from its own recording from now on.
            self._index.setdefault(key, []).append(rec)
            self._used[key] += 1

    def close(self) -> None:
        with self._lock:
            if self._fh is not None:
                self._fh.close()
                self._fh = None


class ReplayTransport:
    """A transport in front of another: answers from the replay cache, records what the model answers."""

    def __init__(self, inner: Transport, cache: ReplayCache) -> None:
        self.inner = inner
        self.cache = cache
        self.model_calls = 0

    def complete(self, prompt: str, schema: dict) -> Completion:
        cache = self.cache
        key = cache.key(prompt, schema)
        if cache.mode is not ReplayMode.record and (rec := cache.lookup(key)) is not None:
            if "error" in rec:
                e = rec["error"]
                err = LlmCallError(e["kind"], e["message"], rec.get("latency_s"))
                err.replayed = True
                raise err
            return Completion(
                text=rec["answer"],
                finish_reason=rec.get("finish_reason", ""),
                prompt_tokens=rec.get("prompt_tokens", 0),
                completion_tokens=rec.get("completion_tokens", 0),
                cached_tokens=rec.get("cached_tokens", 0),
                latency_s=rec.get("latency_s") or 0.0,
                replayed=True,
            )
        if cache.mode is ReplayMode.replay:
            raise cache.miss(prompt)
        self.model_calls += 1
        try:
            c = self.inner.complete(prompt, schema)
        except LlmCallError as err:
            cache.write(key, prompt, schema, None, err)
            raise
        cache.write(key, prompt, schema, c, None)
        return c

    def preflight(self) -> None:
        if self.cache.mode is not ReplayMode.replay:  # pure replay needs no server
            self.inner.preflight()

    def close(self) -> None:
        self.cache.close()
        self.inner.close()
