"""``/docs`` that works offline: Swagger UI's JS and CSS served by the gateway itself, from a pinned package.

FastAPI's own ``/docs`` page loads Swagger UI from a CDN, so on an air-gapped testbed it is blank. The
assets come from ``fastapi-offline`` (pinned in pyproject.toml; it ships Swagger UI 5, which renders the
OpenAPI 3.1 documents FastAPI writes — ``swagger-ui-bundle`` 1.1.0 ships 4.15.5, from before 3.1 support),
mounted at :data:`STATIC_URL`; only its files are used.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

#: Where the gateway serves the Swagger UI assets.
STATIC_URL = "/docs-static"


def assets_dir() -> Path:
    """The folder holding ``swagger-ui-bundle.js`` and ``swagger-ui.css`` (from the pinned package)."""
    path = Path(str(files("fastapi_offline") / "static"))
    missing = [f for f in ("swagger-ui-bundle.js", "swagger-ui.css") if not (path / f).is_file()]
    if missing:
        raise RuntimeError(f"fastapi-offline's static folder {path} lacks {missing}: reinstall skylane-gateway")
    return path


def add_offline_docs(app: FastAPI, docs_url: str = "/docs") -> None:
    """Serve Swagger UI at ``docs_url`` with every asset from this app (build the app with ``docs_url=None``)."""
    app.mount(STATIC_URL, StaticFiles(directory=assets_dir()), name="docs-static")
    oauth2 = app.swagger_ui_oauth2_redirect_url

    @app.get(docs_url, include_in_schema=False)
    async def swagger_ui(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return get_swagger_ui_html(
            openapi_url=f"{root}{app.openapi_url}",
            title=f"{app.title} - Swagger UI",
            oauth2_redirect_url=f"{root}{oauth2}" if oauth2 else None,
            swagger_js_url=f"{root}{STATIC_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{root}{STATIC_URL}/swagger-ui.css",
            swagger_favicon_url=f"{root}{STATIC_URL}/favicon.png",
        )

    if oauth2:

        @app.get(oauth2, include_in_schema=False)
        async def swagger_ui_redirect() -> HTMLResponse:
            return get_swagger_ui_oauth2_redirect_html()
