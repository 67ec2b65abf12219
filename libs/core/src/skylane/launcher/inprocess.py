"""Every service in one process on one shared bus session: the deployment for fast sweeps and benchmarks.

The services are the same classes the launcher runs as processes (one code path); only the session is
shared. Each ``skylane.<pkg>.service`` module names its classes ``<Pkg>Service`` and ``<Pkg>Settings``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field

from skylane.bus import Bus, BusMode, BusSettings
from skylane.runtime import Service

#: What an episode needs; the gateway is the human-facing front and is left out by default.
EPISODE_SERVICES: tuple[str, ...] = ("memory-store", "channel", "haps-meta", "uav-agent", "sim")


def service_classes(service: str) -> tuple[type[Service], type]:
    pkg = service.replace("-", "_")
    mod = importlib.import_module(f"skylane.{pkg}.service")
    stem = "".join(p.capitalize() for p in pkg.split("_"))
    return getattr(mod, f"{stem}Service"), getattr(mod, f"{stem}Settings")


@dataclass
class InProcessStack:
    services: tuple[str, ...] = EPISODE_SERVICES
    bus: Bus | None = None
    settings_overrides: dict[str, dict] = field(default_factory=dict)
    running: dict[str, Service] = field(default_factory=dict)
    _own_bus: bool = False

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
                cls, settings_cls = service_classes(svc)
                overrides = {"instance": f"{svc}-inproc", **self.settings_overrides.get(svc, {})}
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
