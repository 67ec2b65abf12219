"""The gateway service process: the REST API (uvicorn in a thread), the registry and the recorders.

``python -m skylane.gateway`` runs it. The API thread is stopped by the runtime's SIGTERM handling
(``on_stop`` tells uvicorn to exit and gives it one second), within the service's stop budget.
"""

from __future__ import annotations

import logging
import os
import secrets
import threading
import time

import uvicorn

from skylane.bus import Bus, LiveSet
from skylane.runtime import Service, run_service

from .api import create_app
from .episodes import EpisodeManager
from .registry import EpisodeRegistry
from .settings import GatewaySettings

log = logging.getLogger("skylane.gateway")

_web_viewer_started: int | None = None  # the SDK's web viewer is process-wide: start it once


class GatewayService(Service):
    name = "gateway"

    def __init__(self, bus: Bus, settings: GatewaySettings) -> None:
        super().__init__(bus, settings)
        self.settings: GatewaySettings = settings
        self.token_generated = settings.auth_token is None
        self.token = settings.auth_token or secrets.token_urlsafe(24)
        self.registry: EpisodeRegistry | None = None
        self.manager: EpisodeManager | None = None
        self.server: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None
        self.url = ""

    def on_start(self) -> None:
        s = self.settings
        self.registry = EpisodeRegistry(s.registry_path)
        self.manager = EpisodeManager(self.bus, self.registry, s)
        self.live = LiveSet(self.bus).start()
        app = create_app(self.manager, s, self.health, self.token, alive=self.live.snapshot)
        config = uvicorn.Config(
            app, host=s.host, port=s.port, log_config=None, access_log=False, timeout_graceful_shutdown=1
        )
        self.server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self.server.run, name="uvicorn", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 10.0
        while not self.server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError(f"the REST API could not start on {s.host}:{s.port} (port taken?)")
            time.sleep(0.02)
        port = self.server.servers[0].sockets[0].getsockname()[1]
        self.url = f"http://{s.host}:{port}"
        self._start_web_viewer()
        threading.Thread(target=self._recover, name="registry-recover", daemon=True).start()
        if self.token_generated:
            log.warning(
                "no SKYLANE_GATEWAY_AUTH_TOKEN set; generated a bearer token for this run",
                extra={"auth_token": self.token},
            )
        log.info("gateway listening", extra={"url": self.url, "docs": f"{self.url}/docs"})

    def _start_web_viewer(self) -> None:
        global _web_viewer_started
        port = self.settings.rerun_web_port
        if port is None or _web_viewer_started == port:
            return
        try:
            import rerun as rr

            rr.serve_web_viewer(web_port=port, open_browser=False)
            _web_viewer_started = port
        except Exception:  # live viewing is optional: the recordings are still written
            log.exception("could not start the Rerun web viewer", extra={"port": port})

    def _recover(self) -> None:
        assert self.manager is not None
        try:
            self.manager.recover()
        except Exception:
            log.exception("registry recovery failed")

    def on_stop(self) -> None:
        if self.server is not None:
            self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(1.0)
        if self.manager is not None:
            self.manager.close()
        if self.registry is not None:
            self.registry.close()

    def health_detail(self) -> dict:
        m = self.manager
        web = self.settings.rerun_web_port
        return {
            "url": self.url,
            "docs_url": f"{self.url}/docs" if self.url else "",
            "viewer_url": f"http://{self.settings.viewer_host()}:{web}" if web else None,
            "token_generated": self.token_generated,
            "live_episodes": m.live_episodes() if m else [],
            "ignored_liveliness_keys": getattr(getattr(self, "live", None), "ignored", 0),  # malformed tokens
            "reconcile": dict(m.reconciler.stats) if m and m.reconciler else {},
            **(m.stats if m else {}),
        }


def main(argv: list[str] | None = None) -> int:
    # The gateway sends only control messages; the one of 3 KiB or more (EpisodeStart, the whole scenario) would
    # give it a 16 MiB shared-memory pool, used from its second launch, that the sim then maps as well (+17 MB in
    # each; docs/reliability.md, "Leaks"). No pool of its own (SKYLANE_BUS_SHM_POOL_MIB): an operator's value wins.
    os.environ.setdefault("SKYLANE_BUS_SHM_POOL_MIB", "0")
    return run_service(GatewayService, GatewaySettings, argv)
