"""The two ways to reach a model: the official Ollama client, and any OpenAI-compatible server over httpx.

A transport sends one prompt with a structured-output schema and returns the raw text with the token
counts the server reports (prompt, generated, and prompt tokens served from the server's prompt cache).
Every failure becomes a :class:`LlmCallError` with a short ``kind`` (timeout, unreachable, http_<status>,
model_not_found, queue_full, truncated, empty) so the policy can count it and retry once.

``preflight()`` checks at episode set-up that the server answers and has the model, and raises
:class:`PreflightError` with what to run otherwise (no episode of rule decisions under an LLM label).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Protocol

import httpx
import ollama

from skylane.schemas.agent_config import BackendKind, LlmConfig, OllamaApi, OpenAiResponseFormat

DEFAULT_OLLAMA_URL = "http://127.0.0.1:11434"
DEFAULT_OPENAI_URL = "http://127.0.0.1:8000/v1"


class LlmCallError(RuntimeError):
    def __init__(self, kind: str, message: str, latency_s: float | None = None) -> None:
        super().__init__(f"{kind}: {message}")
        self.kind = kind
        self.message = message
        #: Seconds the failed call took (set by the transports; a replayed failure carries the recorded one).
        self.latency_s = latency_s
        self.replayed = False  # True when the replay cache raised it (no model call)


class PreflightError(ValueError):
    """The tier's server or model is not there: the episode is refused with this message."""


@dataclass(frozen=True)
class Completion:
    text: str
    finish_reason: str = ""
    prompt_tokens: int = 0  # prompt tokens the server evaluated or reused
    completion_tokens: int = 0  # generated tokens
    cached_tokens: int = 0  # prompt tokens served from the server's prompt (prefix) cache
    latency_s: float = 0.0  # seconds of the call
    replayed: bool = False  # answered by the replay cache, no model call


class Transport(Protocol):
    def complete(self, prompt: str, schema: dict) -> Completion: ...

    def preflight(self) -> None: ...

    def close(self) -> None: ...


def _check_finish(text: str, finish: str | None, t0: float, **tokens: int) -> Completion:
    lat = time.perf_counter() - t0
    if finish == "length":
        raise LlmCallError("truncated", f"answer cut at the token limit: {text[-60:]!r}", lat)
    if not text.strip():
        raise LlmCallError("empty", "the model returned no text", lat)
    return Completion(text=text, finish_reason=finish or "", latency_s=lat, **tokens)


def _openai_tokens(obj: dict) -> dict[str, int]:
    """Token counts of an OpenAI-style answer; llama.cpp's server adds ``timings`` (cache_n = reused)."""
    usage = obj.get("usage") or {}
    timings = obj.get("timings") or {}
    details = usage.get("prompt_tokens_details") or {}
    cached = details.get("cached_tokens")
    if cached is None:
        cached = timings.get("cache_n", 0)
    prompt = usage.get("prompt_tokens")
    if prompt is None:
        prompt = timings.get("prompt_n", 0) + timings.get("cache_n", 0)
    done = usage.get("completion_tokens", timings.get("predicted_n", 0))
    return {"prompt_tokens": int(prompt or 0), "completion_tokens": int(done or 0), "cached_tokens": int(cached or 0)}


def _unreachable(tier_backend: str, url: str, exc: Exception, what_to_run: str) -> PreflightError:
    return PreflightError(
        f"{tier_backend} server at {url} is not reachable ({type(exc).__name__}: {exc}); {what_to_run}"
    )


class OpenAiTransport:
    """``POST {base_url}/chat/completions`` (vLLM, SGLang, llama.cpp server, Ollama /v1)."""

    def __init__(self, cfg: LlmConfig) -> None:
        self.cfg = cfg
        self.base_url = (cfg.base_url or DEFAULT_OPENAI_URL).rstrip("/")
        headers = {}
        if key := os.environ.get(cfg.api_key_env):
            headers["Authorization"] = f"Bearer {key}"
        limits = httpx.Limits(max_connections=cfg.max_concurrency, max_keepalive_connections=cfg.max_concurrency)
        self._http = httpx.Client(base_url=self.base_url, headers=headers, timeout=cfg.timeout_s, limits=limits)

    def body(self, prompt: str, schema: dict) -> dict:
        cfg = self.cfg
        if cfg.openai_response_format is OpenAiResponseFormat.json_object:
            fmt = {"type": "json_object", "schema": schema}
        else:
            fmt = {"type": "json_schema", "json_schema": {"name": "answer", "schema": schema, "strict": True}}
        body = {
            "model": cfg.model,
            "messages": [{"role": "user", "content": prompt}],  # one user turn: some chat formats drop system
            # Always sent: some servers (Ollama /v1) force 1.0 when they are omitted.
            "temperature": cfg.temperature,
            "top_p": 1.0,
            "max_tokens": cfg.num_predict,
            "response_format": fmt,
            "stream": False,
        }
        if cfg.seed is not None:
            body["seed"] = cfg.seed
        return body

    def complete(self, prompt: str, schema: dict) -> Completion:
        t0 = time.perf_counter()
        try:
            r = self._http.post("/chat/completions", json=self.body(prompt, schema))
        except httpx.TimeoutException as exc:
            msg = f"no answer within {self.cfg.timeout_s} s ({type(exc).__name__})"
            raise LlmCallError("timeout", msg, time.perf_counter() - t0) from None
        except httpx.TransportError as exc:
            raise LlmCallError("unreachable", f"{self.base_url}: {exc}", time.perf_counter() - t0) from None
        if r.status_code != 200:
            kind = {404: "model_not_found", 503: "queue_full", 429: "queue_full"}.get(r.status_code)
            raise LlmCallError(kind or f"http_{r.status_code}", r.text[:300], time.perf_counter() - t0)
        try:
            obj = r.json()
            choice = obj["choices"][0]
            text = choice["message"]["content"] or ""
            tokens = _openai_tokens(obj)
        except (ValueError, KeyError, IndexError, TypeError, AttributeError) as exc:
            msg = f"not an OpenAI chat completion: {exc!r}"
            raise LlmCallError("bad_response", msg, time.perf_counter() - t0) from None
        return _check_finish(text, choice.get("finish_reason"), t0, **tokens)

    def preflight(self) -> None:
        """GET {base_url}/models answers and lists the configured model."""
        cfg = self.cfg
        run = (
            f"start an OpenAI-compatible server there serving {cfg.model!r} (e.g. `vllm serve {cfg.model}`, "
            f"`llama-server -m <gguf> --alias {cfg.model}`) or set the tier's base_url / backend"
        )
        try:
            r = self._http.get("/models", timeout=cfg.preflight_timeout_s)
        except httpx.HTTPError as exc:
            raise _unreachable("openai", self.base_url, exc, run) from None
        if r.status_code != 200:
            raise PreflightError(f"openai server at {self.base_url}: GET /models answered HTTP {r.status_code}; {run}")
        try:
            ids = [m["id"] for m in r.json()["data"]]
        except (ValueError, KeyError, TypeError) as exc:
            raise PreflightError(f"openai server at {self.base_url}: GET /models is no model list ({exc!r})") from None
        if cfg.model not in ids:
            raise PreflightError(
                f"model {cfg.model!r} is not served by the openai server at {self.base_url} "
                f"(it serves {', '.join(map(repr, ids)) or 'nothing'}): {run}"
            )

    def close(self) -> None:
        self._http.close()


class OllamaTransport:
    """The official ``ollama`` client: ``/api/generate`` (default) or ``/api/chat`` with ``format`` = schema."""

    def __init__(self, cfg: LlmConfig) -> None:
        self.cfg = cfg
        self.host = cfg.base_url or os.environ.get("OLLAMA_HOST") or DEFAULT_OLLAMA_URL
        headers = {}
        if key := os.environ.get(cfg.api_key_env):
            headers["Authorization"] = f"Bearer {key}"
        # The client's default timeout is none: always set one.
        self._client = ollama.Client(host=self.host, timeout=cfg.timeout_s, headers=headers)

    def options(self) -> dict:
        cfg = self.cfg
        opts = {"temperature": cfg.temperature, "num_predict": cfg.num_predict, "num_ctx": cfg.num_ctx}
        if cfg.seed is not None:
            opts["seed"] = cfg.seed
        return opts

    def complete(self, prompt: str, schema: dict) -> Completion:
        cfg = self.cfg
        t0 = time.perf_counter()
        common = {"format": schema, "think": False, "options": self.options(), "keep_alive": cfg.keep_alive}
        try:
            if cfg.ollama_api is OllamaApi.chat:
                r = self._client.chat(model=cfg.model, messages=[{"role": "user", "content": prompt}], **common)
                text = r.message.content or ""
            else:
                r = self._client.generate(model=cfg.model, prompt=prompt, **common)
                text = r.response or ""
        except ollama.ResponseError as exc:
            kind = {404: "model_not_found", 503: "queue_full", 429: "queue_full"}.get(exc.status_code)
            raise LlmCallError(
                kind or f"http_{exc.status_code}", str(exc.error)[:300], time.perf_counter() - t0
            ) from None
        except httpx.TimeoutException as exc:
            msg = f"no answer within {cfg.timeout_s} s ({type(exc).__name__})"
            raise LlmCallError("timeout", msg, time.perf_counter() - t0) from None
        except (ConnectionError, httpx.TransportError) as exc:
            raise LlmCallError("unreachable", f"{self.host}: {exc}", time.perf_counter() - t0) from None
        tokens = {
            "prompt_tokens": int(getattr(r, "prompt_eval_count", None) or 0),
            "completion_tokens": int(getattr(r, "eval_count", None) or 0),
        }
        return _check_finish(text, getattr(r, "done_reason", None), t0, **tokens)

    def preflight(self) -> None:
        """The server answers ``POST /api/show`` for the configured model (404 = not pulled).

        Raw HTTP on the client's connection (its URL normalisation and headers), not ``Client.show``,
        whose response model breaks on servers that leave fields out."""
        cfg = self.cfg
        pull = f"`ollama pull {cfg.model}`"
        http: httpx.Client = self._client._client
        try:
            r = http.post("/api/show", json={"model": cfg.model}, timeout=cfg.preflight_timeout_s)
        except httpx.HTTPError as exc:
            run = f"start it (`ollama serve`, or the compose `llm` profile) and run {pull}, or set the tier's base_url"
            raise _unreachable("ollama", self.host, exc, run) from None
        if r.status_code == 404:
            raise PreflightError(
                f"model {cfg.model!r} is not on the ollama server at {self.host}: run {pull} (OLLAMA_HOST={self.host})"
            )
        if r.status_code != 200:
            raise PreflightError(
                f"ollama server at {self.host} answered HTTP {r.status_code} to /api/show: {r.text[:200]}"
            )

    def close(self) -> None:
        inner = getattr(self._client, "_client", None)
        if inner is not None:
            inner.close()


def make_transport(cfg: LlmConfig) -> Transport:
    if cfg.backend is BackendKind.ollama:
        return OllamaTransport(cfg)
    if cfg.backend is BackendKind.openai:
        return OpenAiTransport(cfg)
    raise ValueError(f"backend {cfg.backend.value!r} talks to no model server")
