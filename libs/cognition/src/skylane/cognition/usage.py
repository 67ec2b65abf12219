"""What the LLM tiers of this process cost: a process-wide ledger of model calls and tokens per tier.

Every outcome of an :class:`~skylane.cognition.llm_policy.LlmEngine` (a decision or a reflection, live,
cached, replayed or fallen back) adds to :data:`LEDGER`: outcomes, fallbacks, model calls (requests that
reached a server; a retry is a second call), replayed exchanges, prompt / cached / generated tokens as the
server reported them, and the wall time of those calls. A caller that runs one episode at a time in a
process (the lab's sweep worker, like its ``cpu_s``) takes a :func:`snapshot` before and :func:`since` after
the episode: the difference is that episode's cost (``EpisodeRecord.llm``, ``skylane lab report``'s cost
columns). Rule policies never touch it, so a rule-based episode costs zero model calls.
"""

from __future__ import annotations

import threading
from collections import Counter, defaultdict

#: The counters of one tier, in the order the report shows them.
FIELDS = (
    "outcomes",
    "fallbacks",
    "model_calls",
    "replayed",
    "prompt_tokens",
    "cached_tokens",
    "completion_tokens",
    "latency_s",
)


class UsageLedger:
    """Counters per tier ('uav', 'haps'). Thread-safe; never reset (callers take differences)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._c: defaultdict[str, Counter[str]] = defaultdict(Counter)

    def add(self, tier: str, **counts: float) -> None:
        unknown = set(counts) - set(FIELDS)
        if unknown:
            raise ValueError(f"unknown usage counters {sorted(unknown)} (known: {', '.join(FIELDS)})")
        with self._lock:
            self._c[tier].update(counts)

    def snapshot(self) -> dict[str, dict[str, float]]:
        with self._lock:
            return {tier: {k: c[k] for k in FIELDS} for tier, c in self._c.items()}

    def since(self, before: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
        """The counters added since ``before`` (a :meth:`snapshot`), per tier that saw any outcome."""
        out = {}
        for tier, now in self.snapshot().items():
            was = before.get(tier, {})
            d = {k: now[k] - was.get(k, 0) for k in FIELDS}
            if d["outcomes"]:
                d["latency_s"] = round(d["latency_s"], 6)
                out[tier] = {k: (int(v) if k != "latency_s" else v) for k, v in d.items()}
        return out


#: The ledger of this process.
LEDGER = UsageLedger()


def snapshot() -> dict[str, dict[str, float]]:
    return LEDGER.snapshot()


def since(before: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    return LEDGER.since(before)
