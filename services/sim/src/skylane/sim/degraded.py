"""Whether an episode ran degraded, and why: the one definition (issue 18) that every report uses.

An episode is *degraded* when part of the stack was missing while it ran and something stood in for it. The
sim counts each cause as it happens; :func:`degraded_reasons` turns the counts into one line per cause, which
the final :class:`~skylane.schemas.EpisodeStatus` (``degraded``, ``degraded_reasons``) and ``metrics.json``
carry. The causes:

* **an agent host lost** (its liveliness token vanished, it stopped answering, or it did not answer its
  assignment), with the UAVs it flew and where they went;
* **UAVs on the sim's hold-position fallback** (:mod:`.hold`): nobody could fly them for a while;
* **HAPS directives missing** (haps-meta did not answer): the sim applied Idle in their place;
* **memory calls that failed** (``memory_unavailable`` in the metrics): decisions made without memories;
* **an LLM fallback share above** ``agents.max_fallback_share``: the share of a tier's directives that came
  from the policy's safe fallback (invalid, refused, late or unreachable model) instead of its backend.

A deadline missed now and then (``deadline_misses``, ``fallback_actions``) is counted but is not a cause by
itself: a host that keeps missing is dropped, which is one.
"""

from __future__ import annotations

from collections.abc import Iterable


def _count(value: object) -> int:
    """A count that may be an int or a mapping of counts (per tier)."""
    if isinstance(value, dict):
        return sum(_count(v) for v in value.values())
    return int(value) if isinstance(value, int | float) else 0


def degraded_reasons(
    summary: dict,
    *,
    hosts_lost: Iterable[tuple[int, str, str, list[int]]] = (),
    hold_uavs: Iterable[int] = (),
    hold_uav_ticks: int = 0,
    max_fallback_share: float = 1.0,
    extra: Iterable[str] = (),
) -> list[str]:
    """One line per cause; empty when the episode ran whole. ``summary`` is the metrics summary (its
    ``haps_fallbacks``, ``memory_unavailable`` and ``decision_outcomes``); ``hosts_lost`` the host pool's
    (tick, host, why, UAVs); ``hold_uavs`` / ``hold_uav_ticks`` the hold-position fallback's use; ``extra``
    causes the caller names itself (a service restarted under the launcher, say)."""
    out: list[str] = []
    for tick, host, why, uavs in hosts_lost:
        out.append(f"agent host {host} {why} at tick {tick}, flying UAVs {sorted(uavs)}")
    hold = sorted(set(int(u) for u in hold_uavs))
    if hold:
        out.append(f"UAVs {hold} flew the sim's hold-position fallback (no controller) for {hold_uav_ticks} UAV-ticks")
    haps = _count(summary.get("haps_fallbacks", 0))
    if haps:
        out.append(f"{haps} HAPS directives missing (haps-meta did not answer): Idle applied in their place")
    mem = summary.get("memory_unavailable", 0)
    n_mem = _count(mem)
    if n_mem:
        per = f" ({', '.join(f'{k}: {_count(v)}' for k, v in sorted(mem.items()))})" if isinstance(mem, dict) else ""
        out.append(f"{n_mem} decisions made without memories (memory-store calls failed or late){per}")
    for tier, counts in sorted((summary.get("decision_outcomes") or {}).items()):
        total = sum(int(v) for v in counts.values())
        fallback = int(counts.get("fallback", 0))
        if tier == "haps":  # the sim's own stand-ins for missing directives are counted above
            fallback -= min(fallback, haps)
            total -= min(total, haps)
        if total and fallback / total > max_fallback_share:
            out.append(
                f"{tier} tier: {fallback} of {total} directives ({fallback / total:.0%}) from the policy's safe "
                f"fallback, above agents.max_fallback_share = {max_fallback_share:g}"
            )
    out.extend(extra)
    return out
