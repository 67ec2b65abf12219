"""Case-based choice among a rule table's allowed answers, from retrieved memories (both rule reasoners).

The rule reasoners' *memory-grounded* mode (docs/agents.md, "Memory-grounded rule reasoning"). For a
situation the table names its own answer and the alternatives it also allows (candidate 0 is always the
table's answer). A *case* is a retrieved memory record — one of the top-K nearest by φ — that was taken
in the same situation (the features the table reads) with one of those candidates as its action. A case
gives its candidate an outcome: the scalarised reward w·R stored with it, and whether it *failed* (a UAV
record with the separation penalty −C_safe < 0, a crash; a HAPS record whose next observation was over
C_max, a capacity violation).

:func:`choose` ranks the candidates (the lowest key wins; ties by table order, so the choice is
deterministic for given memories):

1. candidates with cases and no failure, best mean w·R first;
2. candidates without cases, in table order (the table's own answer first);
3. candidates that failed, best mean w·R first (only when every candidate failed or none is left).

With no case at all the table's answer stands: without memories (the ``no-memory`` ablation, an empty
pool) the reasoner is the plain rule table. An alternative gets cases only after it was chosen, so a
rule reasoner leaves its table only where a past outcome says so.
"""

from __future__ import annotations

from collections.abc import Sequence


def choose(n: int, idx: Sequence[int], scalar: Sequence[float], failed: Sequence[bool]) -> int:
    """The candidate (0 … n−1) to take, given cases as parallel sequences: candidate index, w·R, failed."""
    if not idx:
        return 0
    total = [0.0] * n
    count = [0] * n
    bad = [False] * n
    for i, v, f in zip(idx, scalar, failed, strict=True):
        total[i] += v
        count[i] += 1
        bad[i] = bad[i] or f

    best, best_key = 0, (3, 0.0, 0)
    for i in range(n):
        c = count[i]
        key = (1, 0.0, i) if c == 0 else (2 if bad[i] else 0, -total[i] / c, i)
        if key < best_key:
            best, best_key = i, key
    return best


def failed_candidates(n: int, idx: Sequence[int], failed: Sequence[bool]) -> list[bool]:
    """Per candidate: whether one of its cases failed (for a rationale)."""
    out = [False] * n
    for i, f in zip(idx, failed, strict=True):
        out[i] = out[i] or f
    return out
