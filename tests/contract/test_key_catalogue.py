"""The key catalogue's op lists (skylane.schemas.keys *_OPS, and the layout in its docstring) are exactly the
queryables the services declare: every service of the stack is started on one recording bus session."""

from __future__ import annotations

import re
from collections import defaultdict

from skylane.bus import Bus, BusMode, BusSettings
from skylane.lab.stack import EPISODE_SERVICES, InProcessStack
from skylane.schemas import keys


class _Recording:
    """A bus session that remembers every key a queryable is declared on (everything else passes through)."""

    def __init__(self, bus: Bus) -> None:
        self._bus = bus
        self.declared: list[str] = []

    def queryable(self, key, model, handler):
        self.declared.append(key)
        return self._bus.queryable(key, model, handler)

    def __getattr__(self, name):
        return getattr(self._bus, name)


def _ops(declared: list[str]) -> dict[str, set[str]]:
    """tier → the ops declared under it (from the key shapes of the catalogue)."""
    shapes = {
        "ctl": rf"^{keys.ROOT}/ctl/episode/([^/]+)$",
        "channel": rf"^{keys.ROOT}/ep/\*/channel/([^/]+)$",
        "haps": rf"^{keys.ROOT}/ep/\*/haps/([^/]+)$",
        "host": rf"^{keys.ROOT}/ep/\*/host/[^/]+/([^/]+)$",
        "memory": rf"^{keys.ROOT}/memory/([^/]+)$",
        "health": rf"^{keys.ROOT}/health/[^/]+/[^/]+$",
    }
    out: dict[str, set[str]] = defaultdict(set)
    for key in declared:
        tier = [t for t, shape in shapes.items() if re.match(shape, key)]
        assert len(tier) == 1, f"queryable {key!r} fits no (or several) shapes of the key catalogue"
        m = re.match(shapes[tier[0]], key)
        out[tier[0]].add(m.group(1) if m.groups() else "")
    return out


CATALOGUE = {
    "ctl": keys.CTL_OPS,
    "channel": keys.CHANNEL_OPS,
    "haps": keys.HAPS_OPS,
    "host": keys.HOST_OPS,
    "memory": keys.MEMORY_OPS,
}


def test_every_service_declares_exactly_the_catalogued_ops(tmp_path):
    bus = Bus(BusSettings(mode=BusMode.peer, listen=[], connect=[]), name="catalogue")
    rec = _Recording(bus)
    try:
        over = {"memory-store": {"db_path": str(tmp_path / "mem.sqlite")}}
        with InProcessStack(services=list(EPISODE_SERVICES), bus=rec, settings_overrides=over) as stack:
            assert set(stack.running) >= {"sim", "channel", "haps-meta", "uav-agent", "memory-store"}
    finally:
        bus.close()
    got = _ops(rec.declared)
    assert len(got.pop("health")) == 1  # every service its health queryable (one shape)
    assert {t: sorted(v) for t, v in got.items()} == {t: sorted(v) for t, v in CATALOGUE.items()}
    for ops in CATALOGUE.values():
        assert len(set(ops)) == len(ops)


def test_the_layout_names_each_op_list():
    """The layout in the catalogue's docstring points at the tuples, so the prose cannot list other ops."""
    doc = keys.__doc__
    for name in ("CTL_OPS", "CHANNEL_OPS", "HAPS_OPS", "HOST_OPS", "MEMORY_OPS"):
        assert f"({name})" in doc, name
    # no op list written out by hand in the layout (what drifted before: 'reward', no 'end', no 'meta')
    assert not re.search(r"\((?:[a-z_]+, )+[a-z_]+\)", doc.split("Per-episode")[0])
