"""Bus settings: how a service joins the Zenoh network."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

#: The launcher's router listens here; local services connect to it.
DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"


class BusMode(str, Enum):
    peer = "peer"
    client = "client"
    router = "router"


class LocalDispatch(str, Enum):
    """How a request answered inside the same session is run (skylane.bus.local)."""

    inline = "inline"
    worker = "worker"
    off = "off"


class BusSettings(BaseSettings):
    """Zenoh session settings. Environment: ``SKYLANE_BUS_MODE``, ``SKYLANE_BUS_CONNECT`` (JSON list or
    comma-separated), ``SKYLANE_BUS_LISTEN``, ``SKYLANE_BUS_CONFIG_FILE`` (a Zenoh JSON5 file, which then
    wins over everything else; ``ZENOH_CONFIG`` is honoured too)."""

    model_config = SettingsConfigDict(env_prefix="SKYLANE_BUS_", extra="forbid")

    mode: BusMode = Field(default=BusMode.peer, description="peer (local default), client (to zenohd), router.")
    connect: list[str] = Field(default_factory=lambda: [DEFAULT_ROUTER_ENDPOINT], description="Endpoints to dial.")
    listen: list[str] | None = Field(
        default=None,
        description="Endpoints to listen on. None: peers listen on a random loopback port, clients on none.",
    )
    config_file: Path | None = Field(default=None, description="Zenoh JSON5 config file; overrides the fields above.")
    connect_timeout_s: float | None = Field(
        default=None,
        gt=0,
        description="Client mode: seconds to reach an endpoint in ``connect`` before opening the session fails "
        "(BusError). None: keep trying (a service whose router is not up yet).",
    )
    lease_ms: int = Field(default=2000, ge=500, description="Link lease: how fast a frozen peer is declared dead.")
    query_timeout_s: float = Field(default=5.0, gt=0, description="Default timeout of a request.")
    shm_pool_mib: int = Field(
        default=16,
        ge=0,
        description="MiB of this session's own shared-memory pool (Zenoh's transport optimisation; default 16, "
        "Zenoh's): a message of 3 KiB or more to a receiver on the same host is copied into it, and every such "
        "receiver maps the whole pool. Zenoh creates the pool at the session's first such message and uses it from "
        "the next. 0: no pool, for a session that sends only control messages; it still reads other sessions' pools.",
    )
    local_dispatch: LocalDispatch = Field(
        default=LocalDispatch.inline,
        description="A request answered by a queryable of the same session skips encoding and the wire "
        "(skylane.bus.local): inline on the caller's thread, or on a worker thread (abandoned at the "
        "deadline); off: every request goes through Zenoh, as between processes.",
    )

    direct_replies: bool = Field(
        default=True,
        description="Repeated requests (a Querier, send_many) to a Skylane queryable go as a put to that "
        "queryable's own key and come back as a put (skylane.bus.session._Routes): the same messages and errors "
        "as the query, cheaper for Zenoh. Off: every request is a query. Always off with config_file (a "
        "deployment's own Zenoh config, e.g. access control, may not allow those keys).",
    )

    def zenoh_json5(self) -> str:
        """The session config as JSON5 text (JSON is valid JSON5)."""
        if self.config_file is not None:
            return Path(self.config_file).read_text()
        listen = self.listen
        if listen is None:
            listen = ["tcp/127.0.0.1:0"] if self.mode is BusMode.peer else []
        cfg: dict = {
            "mode": self.mode.value,
            "connect": {"endpoints": list(self.connect)},
            "listen": {"endpoints": list(listen)},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {
                "link": {"tx": {"lease": self.lease_ms}},
                "shared_memory": {
                    "transport_optimization": {
                        "enabled": self.shm_pool_mib > 0,
                        "pool_size": max(self.shm_pool_mib, 1) << 20,
                    }
                },
            },
        }
        if self.mode is BusMode.client and self.connect_timeout_s is not None:
            # A caller that only asks (``skylane status``) fails fast when no router is there.
            cfg["connect"]["timeout_ms"] = round(self.connect_timeout_s * 1000)
            cfg["connect"]["exit_on_failure"] = True
        elif self.mode is BusMode.client:
            # A client that cannot reach its router should keep trying rather than fail the service at start.
            cfg["connect"]["timeout_ms"] = -1
            cfg["connect"]["exit_on_failure"] = False
        return json.dumps(cfg)
