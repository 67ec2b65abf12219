"""The REST API (FastAPI): episodes, scenarios, health. OpenAPI docs at ``/docs``.

``create_app(manager, settings, health)`` builds the app around an :class:`EpisodeManager`; the
gateway service serves it with uvicorn. Mutating endpoints need ``Authorization: Bearer <token>``;
reads are open unless ``open_reads`` is off (then the header, or ``?token=`` for links a browser
opens, is needed there too).
"""

from __future__ import annotations

import asyncio
import json
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import yaml
from fastapi import APIRouter, Depends, FastAPI, Header, HTTPException, Query, Request
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, Field, ValidationError

from skylane.bus import BusError
from skylane.schemas import EpisodeState, HealthQuery, HealthReport, ScenarioConfig, keys, scenarios
from skylane.schemas.base import EpisodeId

from .docs import add_offline_docs
from .episodes import EpisodeError, EpisodeManager
from .limits import RequestGuard
from .registry import FINAL, EpisodeRecord
from .settings import GatewaySettings

_bearer = HTTPBearer(auto_error=False)
RECORDING_WAIT_S = 30.0  # seconds a recording request waits for a finished episode's recorder to close


class EpisodeCreate(BaseModel):
    """``scenario``: the name of a shipped scenario or a whole scenario inline; ``overrides`` are merged into it."""

    scenario: str | dict[str, Any] = Field(examples=["default"])
    overrides: dict[str, Any] = Field(default_factory=dict, examples=[{"n_uavs": 5, "duration_s": 10}])
    episode_id: EpisodeId | None = None


class ScenarioSummary(BaseModel):
    name: str
    description: str
    n_uavs: int
    duration_s: float
    mode: str


class StopRequest(BaseModel):
    reason: str = Field(default="stopped through the gateway", max_length=200)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def named_scenario(name: str, directory: Path | None = None) -> dict:
    """The scenario file ``name`` names, as data: ``<directory>/<name>.yaml`` first (the gateway's
    scenarios_dir), else a shipped one; HTTP 422 when there is none or it does not validate (a name is never
    a path)."""
    path = (scenarios.path_of(name, directory) if directory is not None else None) or scenarios.path_of(name)
    if path is None:
        known = sorted(
            {*scenarios.names(), *(p.stem for p in directory.glob("*.yaml"))} if directory else scenarios.names()
        )
        msg = f"no scenario {name!r} (a scenario name, not a path); known: {', '.join(known)}"
        raise HTTPException(422, [{"loc": ["body", "scenario"], "msg": msg, "type": "unknown_scenario"}])
    try:
        return ScenarioConfig.from_yaml(path).model_dump(mode="json")
    except (ValidationError, yaml.YAMLError, OSError) as exc:
        msg = f"scenario file {path.name} is not a valid scenario: {str(exc)[:500]}"
        raise HTTPException(422, [{"loc": ["body", "scenario"], "msg": msg, "type": "invalid_scenario"}]) from None


def resolve_scenario(
    body: EpisodeCreate, defaults: dict | None = None, scenarios_dir: Path | None = None
) -> ScenarioConfig:
    """The validated scenario of a request; HTTP 422 naming the field and why otherwise.

    Merge order: the named (or inline) scenario < ``defaults`` (the gateway's defaults file) < ``overrides``.
    """
    data = named_scenario(body.scenario, scenarios_dir) if isinstance(body.scenario, str) else body.scenario
    try:
        return ScenarioConfig.model_validate(_merge(_merge(data, defaults or {}), body.overrides))
    except ValidationError as err:
        detail = [
            {"loc": ["body", "scenario", *e["loc"]], "msg": e["msg"], "type": e["type"]}
            for e in err.errors(include_url=False, include_context=False)
        ]
        raise HTTPException(422, detail) from None


def create_app(
    manager: EpisodeManager,
    settings: GatewaySettings,
    health: Callable[[], HealthReport],
    token: str,
    alive: Callable[[], list[str]] | None = None,
) -> FastAPI:
    """``alive`` lists the live services' liveliness keys (a :class:`skylane.bus.LiveSet`); default: ask the bus."""

    def check(creds: HTTPAuthorizationCredentials | None, query_token: str | None = None) -> None:
        given = creds.credentials if creds is not None else query_token
        if not given or not secrets.compare_digest(given.encode(), token.encode()):
            raise HTTPException(401, "missing or wrong bearer token", headers={"WWW-Authenticate": "Bearer"})

    def write_auth(creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> None:
        check(creds)

    def read_auth(
        creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
        token_q: Annotated[str | None, Query(alias="token", description="Token for links a browser opens.")] = None,
    ) -> None:
        if not settings.open_reads:
            check(creds, token_q)

    # Dependencies attached per route (not as parameters): they stay out of the handlers' signatures.
    writer = [Depends(write_auth)]
    reader = [Depends(read_auth)]

    app = FastAPI(
        title="Skylane gateway",
        version="0.1.0",
        description="Launch, follow and stop Skylane episodes; fetch their metrics and Rerun recordings.",
        docs_url=None,  # add_offline_docs: Swagger UI from this server, not a CDN
        redoc_url=None,
    )
    add_offline_docs(app)
    # outermost (added last): a write without the token, or a body over the limit, is refused before it is read
    app.add_middleware(RequestGuard, token=token, max_body_bytes=settings.max_body_bytes)
    if settings.rerun_web_port:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=[f"http://{settings.viewer_host()}:{settings.rerun_web_port}"],
            allow_methods=["GET"],
            allow_headers=["Authorization"],
        )

    @app.exception_handler(EpisodeError)
    async def _episode_error(_req: Request, exc: EpisodeError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=exc.status_code)

    episodes = APIRouter(prefix="/episodes", tags=["episodes"])

    @episodes.post("", status_code=201, response_model=EpisodeRecord, dependencies=writer)
    def launch(body: EpisodeCreate) -> EpisodeRecord:
        try:
            defaults = settings.scenario_defaults()
        except (ValueError, yaml.YAMLError) as exc:
            raise HTTPException(500, f"gateway scenario_defaults_file is unusable: {exc}") from None
        return manager.launch(resolve_scenario(body, defaults, settings.scenarios_dir), body.episode_id)

    @episodes.get("", response_model=list[EpisodeRecord], dependencies=reader)
    def list_episodes(
        status: EpisodeState | None = None,
        limit: Annotated[int, Query(ge=1, le=1000)] = 100,
        offset: Annotated[int, Query(ge=0, le=2**63 - 1)] = 0,
    ) -> list[EpisodeRecord]:
        return manager.registry.list(status, limit, offset)

    @episodes.get("/{episode_id}", response_model=EpisodeRecord, dependencies=reader)
    def get_episode(episode_id: str) -> EpisodeRecord:
        return manager.get(episode_id)

    @episodes.post("/{episode_id}/stop", response_model=EpisodeRecord, dependencies=writer)
    def stop_episode(episode_id: str, body: StopRequest | None = None) -> EpisodeRecord:
        return manager.stop(episode_id, (body or StopRequest()).reason)

    @episodes.get(
        "/{episode_id}/metrics",
        responses={200: {"content": {"application/json": {}, "text/csv": {}}}},
        dependencies=reader,
    )
    def metrics(
        episode_id: str,
        format: Annotated[str | None, Query(pattern="^(json|csv)$")] = None,
        accept: Annotated[str | None, Header()] = None,
    ):
        rec = manager.get(episode_id)
        out_dir = manager.settings.runs_dir / episode_id
        if format == "csv" or (format is None and accept and "text/csv" in accept):
            path = out_dir / "ticks.csv"
            if not path.is_file():
                raise HTTPException(404, f"no ticks.csv for {episode_id!r} yet (state {rec.state.value})")
            return FileResponse(path, media_type="text/csv", filename=f"{episode_id}-ticks.csv")
        path = out_dir / "metrics.json"
        final = json.loads(path.read_text()) if path.is_file() else None
        return {
            "episode_id": episode_id,
            "state": rec.state.value,
            "final": final is not None,
            "metrics": final or rec.metrics,
        }

    # The .rrd suffix lets the Rerun web viewer recognise the link as a recording.
    @episodes.get("/{episode_id}/recording.rrd", response_class=FileResponse, dependencies=reader)
    @episodes.get("/{episode_id}/recording", response_class=FileResponse, dependencies=reader)
    def recording(episode_id: str) -> FileResponse:
        rec = manager.get(episode_id)
        path = manager.settings.runs_dir / episode_id / "recording.rrd"
        # A finished episode's recorder may still be closing (last messages, footer, compaction): wait for it
        # rather than serve a file that is being rewritten.
        if rec.state in FINAL and not manager.wait_released(episode_id, RECORDING_WAIT_S):
            raise HTTPException(
                503,
                f"the recording of {episode_id!r} is still being written; retry in a few seconds",
                headers={"Retry-After": "5"},
            )
        if not path.is_file():
            raise HTTPException(404, f"no recording for {episode_id!r} (state {rec.state.value})")
        return FileResponse(path, media_type="application/octet-stream", filename=f"{episode_id}.rrd")

    @episodes.get("/{episode_id}/viewer", dependencies=reader)
    def viewer(episode_id: str, request: Request) -> dict:
        return manager.viewer(episode_id, str(request.base_url))

    @episodes.get("/{episode_id}/events", response_class=StreamingResponse, dependencies=reader)
    async def events(episode_id: str, poll_s: Annotated[float, Query(ge=0.05, le=10)] = 0.25):
        """Server-sent events: one ``status`` event per change of the episode, ending with its final state."""
        manager.get(episode_id)

        async def stream():
            last = None
            while True:
                rec = await asyncio.to_thread(manager.registry.get, episode_id)
                if rec is None:
                    return
                if rec.updated_at != last:
                    last = rec.updated_at
                    yield f"event: status\ndata: {rec.model_dump_json()}\n\n"
                if rec.state in FINAL:
                    return
                await asyncio.sleep(poll_s)

        return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"})

    app.include_router(episodes)
    app.state.manager = manager

    @app.get("/scenarios", tags=["scenarios"], response_model=list[ScenarioSummary], dependencies=reader)
    def list_scenarios() -> list[ScenarioSummary]:
        out = []
        for name in scenarios.names():
            sc = scenarios.load(name)
            out.append(
                ScenarioSummary(
                    name=name,
                    description=sc.description,
                    n_uavs=sc.n_uavs,
                    duration_s=sc.duration_s,
                    mode=sc.mode.value,
                )
            )
        return out

    @app.get("/scenarios/{name}", tags=["scenarios"], response_model=ScenarioConfig, dependencies=reader)
    def get_scenario(name: str) -> ScenarioConfig:
        try:
            return scenarios.load(name)
        except KeyError as exc:
            raise HTTPException(404, str(exc.args[0])) from None

    @app.get("/health", tags=["health"])
    def get_health() -> dict:
        """The gateway's own health, and every live service's liveliness and health over the bus."""
        bus = manager.bus
        try:
            live = alive() if alive is not None else bus.alive(keys.alive_all(), timeout_s=1.0)
            replies = bus.request_all(keys.health_all(), HealthQuery(), HealthReport, 1.5)
        except BusError as exc:
            return {"status": "degraded", "gateway": health().model_dump(mode="json"), "error": str(exc)}
        reports = {}
        for _key, rep in replies:
            if isinstance(rep, HealthReport):
                reports[keys.alive(rep.service, rep.instance)] = rep.model_dump(mode="json")
        live = sorted(set(live) | set(reports))  # a service that answers health is alive
        services = [
            {"key": k, "service": keys.parse_alive(k)[0], "instance": keys.parse_alive(k)[1], "health": reports.get(k)}
            for k in live
        ]
        ok = all(s["health"] is not None and s["health"]["status"] == "ok" for s in services)
        return {"status": "ok" if ok else "degraded", "gateway": health().model_dump(mode="json"), "services": services}

    return app
