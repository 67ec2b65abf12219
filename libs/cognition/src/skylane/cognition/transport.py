"""The two ways to reach a model: the official Ollama client, and any OpenAI-compatible server over httpx.

A transport sends one prompt with a structured-output schema and returns the raw text. Every failure
becomes a :class:`LlmCallError` with a short ``kind`` (timeout, unreachable, http_<status>,
model_not_found, queue_full, truncated, empty) so the policy can count it and retry once.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Protocol

import httpx
import ollama

from skylane.schemas.agent_config import BackendKind, LlmConfig, OllamaApi, OpenAiResponseFormat

DEFAULT_OLLAMA_URL = "http://127.0.0.1:11434"
DEFAULT_OPENAI_URL = "http://127.0.0.1:8000/v1"


class LlmCallError(RuntimeError):
    def __init__(self, kind: str, message: str) -> None:
        super().__init__(f"{kind}: {message}")
        self.kind = kind


@dataclass(frozen=True)
class Completion:
    text: str
    finish_reason: str = ""


class Transport(Protocol):
    def complete(self, prompt: str, schema: dict) -> Completion: ...

    def close(self) -> None: ...


def _check_finish(text: str, finish: str | None) -> Completion:
    if finish == "length":
        raise LlmCallError("truncated", f"answer cut at the token limit: {text[-60:]!r}")
    if not text.strip():
        raise LlmCallError("empty", "the model returned no text")
    return Completion(text=text, finish_reason=finish or "")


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
        try:
            r = self._http.post("/chat/completions", json=self.body(prompt, schema))
        except httpx.TimeoutException as exc:
            raise LlmCallError("timeout", f"no answer within {self.cfg.timeout_s} s ({type(exc).__name__})") from None
        except httpx.TransportError as exc:
            raise LlmCallError("unreachable", f"{self.base_url}: {exc}") from None
        if r.status_code != 200:
            kind = {404: "model_not_found", 503: "queue_full", 429: "queue_full"}.get(r.status_code)
            raise LlmCallError(kind or f"http_{r.status_code}", r.text[:300])
        try:
            choice = r.json()["choices"][0]
            text = choice["message"]["content"] or ""
        except (ValueError, KeyError, IndexError, TypeError) as exc:
            raise LlmCallError("bad_response", f"not an OpenAI chat completion: {exc!r}") from None
        return _check_finish(text, choice.get("finish_reason"))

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
            raise LlmCallError(kind or f"http_{exc.status_code}", str(exc.error)[:300]) from None
        except httpx.TimeoutException as exc:
            raise LlmCallError("timeout", f"no answer within {cfg.timeout_s} s ({type(exc).__name__})") from None
        except (ConnectionError, httpx.TransportError) as exc:
            raise LlmCallError("unreachable", f"{self.host}: {exc}") from None
        return _check_finish(text, getattr(r, "done_reason", None))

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
