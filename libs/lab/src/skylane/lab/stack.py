"""Every service in one process on one shared bus session: the deployment for fast sweeps and benchmarks.

The services are the same classes the launcher runs as processes (one code path); only the session is
shared. :data:`REGISTRY` names them explicitly (no import by naming rule): the lab is the one package that
composes the whole stack, so it is the one place that imports every service.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from skylane.bus import Bus, BusMode, BusSettings
from skylane.channel.service import ChannelService, ChannelSettings
from skylane.gateway.service import GatewayService
from skylane.gateway.settings import GatewaySettings
from skylane.haps_meta.service import HapsMetaService, HapsMetaSettings
from skylane.launcher import EPISODE_SERVICES
from skylane.memory_store.service import MemoryStoreService, MemoryStoreSettings
from skylane.runtime import Service, ServiceSettings
from skylane.sim.service import SimService, SimSettings
from skylane.uav_agent.service import UavAgentService, UavAgentSettings

#: service name → (service class, its settings class); the names are the launcher's and compose's.
REGISTRY: Mapping[str, tuple[type[Service], type[ServiceSettings]]] = {
    "memory-store": (MemoryStoreService, MemoryStoreSettings),
    "channel": (ChannelService, ChannelSettings),
    "haps-meta": (HapsMetaService, HapsMetaSettings),
    "uav-agent": (UavAgentService, UavAgentSettings),
    "sim": (SimService, SimSettings),
    "gateway": (GatewayService, GatewaySettings),
}

__all__ = ["EPISODE_SERVICES", "REGISTRY", "InProcessStack"]

#: Settings the in-process deployment gives a service unless told otherwise: its sim writes where the start
#: request says (every client of its bus is this process's own code).
IN_PROCESS: Mapping[str, dict] = {"sim": {"runs_dir_from_request": True}}


@dataclass
class InProcessStack:
    """``services`` (names from :data:`REGISTRY`, started in this order, stopped in reverse) on ``bus``, or on
    a lone peer session of their own. ``settings_overrides`` maps a service name to settings fields."""

    services: tuple[str, ...] = EPISODE_SERVICES
    bus: Bus | None = None
    settings_overrides: dict[str, dict] = field(default_factory=dict)
    registry: Mapping[str, tuple[type[Service], type[ServiceSettings]]] = field(default_factory=lambda: REGISTRY)
    running: dict[str, Service] = field(default_factory=dict)
    _own_bus: bool = False

    def __post_init__(self) -> None:
        unknown = [s for s in (*self.services, *self.settings_overrides) if s not in self.registry]
        if unknown:
            raise ValueError(f"unknown services {unknown}; known: {', '.join(self.registry)}")

    def __enter__(self) -> InProcessStack:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        if self.bus is None:
            # A lone peer with no endpoints: every query is answered inside this session.
            self.bus = Bus(BusSettings(mode=BusMode.peer, listen=[], connect=[]), name="inprocess")
            self._own_bus = True
        try:
            for svc in self.services:
                cls, settings_cls = self.registry[svc]
                overrides = {
                    "instance": f"{svc}-inproc",
                    **IN_PROCESS.get(svc, {}),
                    **self.settings_overrides.get(svc, {}),
                }
                settings = settings_cls.model_validate({**settings_cls().model_dump(), **overrides})
                inst = cls(self.bus, settings)
                inst.start()
                self.running[svc] = inst
        except BaseException:
            self.stop()
            raise

    def __getitem__(self, service: str) -> Service:
        return self.running[service]

    def stop(self) -> None:
        for svc in reversed(list(self.running)):
            self.running.pop(svc).stop()
        if self._own_bus and self.bus is not None:
            self.bus.close()
            self.bus = None
