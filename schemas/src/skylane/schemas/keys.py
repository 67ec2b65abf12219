"""The one catalogue of Zenoh key expressions. Every service builds its keys here.

Layout::

    skylane/alive/<service>/<instance>            liveliness token of a running service
    skylane/health/<service>/<instance>           queryable: HealthReport
    skylane/ctl/episode/<op>                      queryables on the sim, the episode clock (CTL_OPS)
    skylane/ep/<episode>/status                   pub: EpisodeStatus (progress)
    skylane/ep/<episode>/world                    pub: WorldState per tick
    skylane/ep/<episode>/net                      pub: NetworkState per tick
    skylane/ep/<episode>/channel/<op>             queryables on the channel (CHANNEL_OPS)
    skylane/ep/<episode>/haps/<op>                queryables on haps-meta (HAPS_OPS)
    skylane/ep/<episode>/host/<host>/<op>         queryables on a uav-agent host (HOST_OPS)
    skylane/ep/<episode>/events/<kind>            pub: reflections, LLM exchanges, handovers
    skylane/memory/<op>                           queryables on memory-store (MEMORY_OPS)
    skylane/direct/<session>/<n>                  sub: a queryable's direct requests (skylane.bus, not a service)
    skylane/reply/<session>                       sub: a requester's direct replies (skylane.bus)

Per-episode keys sit under ``skylane/ep/<episode>`` so episodes are isolated by prefix and a
recorder can subscribe to ``skylane/ep/<episode>/**``. The ``*_OPS`` tuples are what each service
declares (tests/contract/test_key_catalogue.py starts every service and compares).
"""

from __future__ import annotations

import re

ROOT = "skylane"

#: The sim's episode control: start an episode, stop one, ask for its status.
CTL_OPS = ("start", "stop", "status")
#: The channel, per episode: reset, step (one tick's network state), meta (the HAPS meta-observation),
#: apply (a HAPS directive), info (the episode's static layout), end.
CHANNEL_OPS = ("reset", "step", "meta", "apply", "info", "end")
#: haps-meta, per episode: reset (EpisodeStart), decide (HapsMetaObservation → HapsDirective), end.
HAPS_OPS = ("reset", "decide", "end")
#: A uav-agent host, per episode: assign (AgentAssignment), act (ObservationBatch → ActionBatch), end.
HOST_OPS = ("assign", "act", "end")
#: memory-store: single and batched inserts and queries, and pool count / clear / export.
MEMORY_OPS = ("insert", "insert_batch", "query", "query_batch", "count", "clear", "export")
#: What a service name or instance id inside a liveliness key may be (ServiceSettings.instance's pattern).
NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def _seg(value: str | int, what: str) -> str:
    s = str(value)
    if not s or any(c in s for c in "/*$#?"):
        raise ValueError(f"{what} {s!r} cannot be used in a key expression")
    return s


def alive(service: str, instance: str) -> str:
    return f"{ROOT}/alive/{_seg(service, 'service')}/{_seg(instance, 'instance')}"


def alive_all(service: str | None = None) -> str:
    return f"{ROOT}/alive/{_seg(service, 'service')}/*" if service else f"{ROOT}/alive/**"


def direct(session: str, n: int) -> str:
    """Where the ``n``-th queryable of bus session ``session`` takes direct requests (BusSettings.direct_replies)."""
    return f"{ROOT}/direct/{_seg(session, 'session')}/{_seg(n, 'n')}"


def reply(session: str) -> str:
    """Where bus session ``session`` takes the direct replies to its requests."""
    return f"{ROOT}/reply/{_seg(session, 'session')}"


#: Prefixes of the two key spaces above (what a received direct key or reply key must start with).
DIRECT_PREFIX, REPLY_PREFIX = f"{ROOT}/direct/", f"{ROOT}/reply/"


def health(service: str, instance: str) -> str:
    return f"{ROOT}/health/{_seg(service, 'service')}/{_seg(instance, 'instance')}"


def health_all(service: str | None = None) -> str:
    return f"{ROOT}/health/{_seg(service, 'service')}/*" if service else f"{ROOT}/health/**"


def parse_alive(key: str) -> tuple[str, str]:
    """(service, instance) of a liveliness key; ValueError for anything else (see :func:`is_alive_key`)."""
    parts = key.split("/")
    if len(parts) != 4 or parts[0] != ROOT or parts[1] != "alive" or not all(map(NAME_RE.match, parts[2:])):
        raise ValueError(f"not a liveliness key: {key!r}")
    return parts[2], parts[3]


def is_alive_key(key: str) -> bool:
    """Whether ``key`` is ``skylane/alive/<service>/<instance>`` with names a service could have: tokens
    under ``skylane/alive`` that are not (a foreign or buggy client's) are ignored and counted."""
    try:
        parse_alive(key)
    except ValueError:
        return False
    return True


def ctl(op: str) -> str:
    return f"{ROOT}/ctl/episode/{_seg(op, 'op')}"


def episode(ep: str) -> str:
    return f"{ROOT}/ep/{_seg(ep, 'episode')}"


def episode_all(ep: str) -> str:
    return f"{episode(ep)}/**"


def status(ep: str) -> str:
    return f"{episode(ep)}/status"


def status_all() -> str:
    return f"{ROOT}/ep/*/status"


def world(ep: str) -> str:
    return f"{episode(ep)}/world"


def net(ep: str) -> str:
    return f"{episode(ep)}/net"


def channel(ep: str, op: str) -> str:
    return f"{episode(ep)}/channel/{_seg(op, 'op')}"


def channel_any(op: str) -> str:
    return f"{ROOT}/ep/*/channel/{_seg(op, 'op')}"


def haps(ep: str, op: str) -> str:
    return f"{episode(ep)}/haps/{_seg(op, 'op')}"


def haps_any(op: str) -> str:
    return f"{ROOT}/ep/*/haps/{_seg(op, 'op')}"


def host(ep: str, host_id: str, op: str) -> str:
    return f"{episode(ep)}/host/{_seg(host_id, 'host')}/{_seg(op, 'op')}"


def host_any(host_id: str, op: str) -> str:
    return f"{ROOT}/ep/*/host/{_seg(host_id, 'host')}/{_seg(op, 'op')}"


def events(ep: str, kind: str) -> str:
    return f"{episode(ep)}/events/{_seg(kind, 'kind')}"


def memory(op: str) -> str:
    return f"{ROOT}/memory/{_seg(op, 'op')}"


def episode_of(key: str) -> str | None:
    """The episode id inside a per-episode key, else None."""
    parts = key.split("/")
    if len(parts) >= 3 and parts[0] == ROOT and parts[1] == "ep":
        return parts[2]
    return None
