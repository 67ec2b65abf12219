"""A small HTTP server that speaks Ollama's documented wire format, for the backend tests.

``POST /api/generate`` and ``POST /api/chat`` (non-streaming) answer with the documented response
objects; ``POST /v1/chat/completions`` answers like Ollama's OpenAI-compatible endpoint. The model
checks of the preflight: ``POST /api/show`` (404 ``model 'x' not found`` for a model not pulled),
``GET /api/tags`` and ``GET /v1/models`` (the pulled models). The answer
text is built from the request's structured-output schema (``format`` / ``response_format``), so a
well-behaved request gets a schema-valid answer, as a grammar-constrained server would give.

Failure modes, scripted per request (``server.script``, consumed in order; then ``server.default``):

* ``("ok", None)``: a schema-valid answer generated from the schema; ``("ok", text)``: that text;
* ``("prose", None)``: the schema ignored — free text, as ollama#14645 (Qwen 3.5, /api/chat with
  think=False) does; ``qwen_bug = True`` applies it to every such /api/chat request;
* ``("sleep", seconds)``: answer late (after the client's timeout);
* ``("status", (code, message))``: an HTTP error, e.g. 404 ``model 'x' not found``, 503 queue full;
* ``("truncate", None)``: an answer cut at num_predict (``done_reason: length``).
"""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


def sample(schema: dict, pick: int = 0):
    """A value valid under the small JSON-Schema subset the backends use (enum/const/anyOf/object/array)."""
    if "anyOf" in schema:
        return sample(schema["anyOf"][pick % len(schema["anyOf"])], pick)
    if "const" in schema:
        return schema["const"]
    if "enum" in schema:
        return schema["enum"][pick % len(schema["enum"])]
    t = schema.get("type")
    if t == "object":
        return {k: sample(v, pick) for k, v in schema.get("properties", {}).items()}
    if t == "array":
        n = schema.get("minItems", 0)
        return [sample(schema.get("items", {}), pick + i) for i in range(n)]
    if t == "string":
        return "ok"[: schema.get("maxLength", 2)] or ""
    if t == "integer":
        return 0
    if t == "number":
        return 0.0
    return None


class _Handler(BaseHTTPRequestHandler):
    server: OllamaDouble

    def log_message(self, *_a) -> None:  # keep pytest output clean
        pass

    def _send(self, code: int, obj: dict) -> None:
        raw = json.dumps(obj).encode()
        self.send_response(code)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(raw)))
        self.end_headers()
        self.wfile.write(raw)

    def do_GET(self) -> None:
        srv = self.server
        with srv.lock:
            srv.requests.append((self.path, {}))
        if self.path == "/api/tags":
            self._send(200, {"models": [{"name": m, "model": m} for m in sorted(srv.models)]})
        elif self.path == "/v1/models":
            self._send(200, {"object": "list", "data": [{"id": m, "object": "model"} for m in sorted(srv.models)]})
        else:
            self._send(404, {"error": f"unknown path {self.path}"})

    def do_POST(self) -> None:
        body = json.loads(self.rfile.read(int(self.headers.get("Content-Length", 0))) or b"{}")
        srv = self.server
        if self.path == "/api/show":
            with srv.lock:
                srv.requests.append((self.path, body))
            if body.get("model") in srv.models:
                self._send(200, {"modelfile": f"FROM {body['model']}", "details": {"format": "gguf"}})
            else:
                self._send(404, {"error": f"model '{body.get('model')}' not found"})
            return
        with srv.lock:
            srv.requests.append((self.path, body))
            srv.in_flight += 1
            srv.max_in_flight = max(srv.max_in_flight, srv.in_flight)
            action, arg = srv.script.pop(0) if srv.script else srv.default
        try:
            self._answer(body, action, arg)
        finally:
            with srv.lock:
                srv.in_flight -= 1

    def _answer(self, body: dict, action: str, arg) -> None:
        srv = self.server
        if self.path not in ("/api/generate", "/api/chat", "/v1/chat/completions"):
            self._send(404, {"error": f"unknown path {self.path}"})
            return
        if body.get("model") not in srv.models:
            msg = f"model '{body.get('model')}' not found"
            self._send(404, {"error": msg} if self.path.startswith("/api") else {"error": {"message": msg}})
            return
        if action == "status":
            code, msg = arg
            self._send(code, {"error": msg})
            return
        if action == "sleep":
            time.sleep(arg)
            action, arg = "ok", None
        if self.path == "/v1/chat/completions":
            schema = (body.get("response_format") or {}).get("json_schema", {}).get("schema") or body.get(
                "response_format", {}
            ).get("schema")
        else:
            schema = body.get("format")
        if srv.qwen_bug and self.path == "/api/chat" and body.get("think") is False:
            action = "prose"
        finish = "stop"
        if action == "prose" or not isinstance(schema, dict):
            text = "Sure! I think the UAV should slow down and keep its lane."
        elif action == "truncate":
            text, finish = json.dumps(sample(schema, srv.pick))[:20], "length"
        else:
            text = arg if arg is not None else json.dumps(sample(schema, srv.pick))
        srv.delay_s and time.sleep(srv.delay_s)
        model = body["model"]
        if self.path == "/api/generate":
            self._send(
                200,
                {
                    "model": model,
                    "created_at": "2026-01-01T00:00:00Z",
                    "response": text,
                    "done": True,
                    "done_reason": finish,
                },
            )
        elif self.path == "/api/chat":
            self._send(
                200,
                {
                    "model": model,
                    "created_at": "2026-01-01T00:00:00Z",
                    "message": {"role": "assistant", "content": text},
                    "done": True,
                    "done_reason": finish,
                },
            )
        else:
            self._send(
                200,
                {
                    "id": "x",
                    "object": "chat.completion",
                    "model": model,
                    "choices": [
                        {"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": finish}
                    ],
                },
            )


class OllamaDouble(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, models: tuple[str, ...] = ("qwen3.5:9b", "qwen3.5:122b")) -> None:
        super().__init__(("127.0.0.1", 0), _Handler)
        self.models = set(models)
        self.lock = threading.Lock()
        self.requests: list[tuple[str, dict]] = []
        self.script: list[tuple[str, object]] = []
        self.default: tuple[str, object] = ("ok", None)
        self.qwen_bug = False
        self.pick = 0
        self.delay_s = 0.0
        self.in_flight = 0
        self.max_in_flight = 0
        self._thread = threading.Thread(target=self.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}"

    def __enter__(self) -> OllamaDouble:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()
        self.server_close()
