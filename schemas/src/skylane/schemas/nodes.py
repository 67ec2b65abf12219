"""Node codes and the loads layout: the one place that says how a serving node is written down.

Node codes (every message, every package): a terrestrial base station is its index ``0..B−1``, the HAPS is
:data:`HAPS` and "no node" (outage, or a UAV that no longer flies) is :data:`NO_NODE`. The codes do not
depend on B, so a UAV's serving node reads the same in every scenario.

Loads layout: per-node counts (``NetworkState.loads``, ``ObservationBatch.node_loads``) and the channel's
association arrays put the HAPS after the BSs, at slot ``B`` (:func:`haps_slot`); :func:`to_slots` and
:func:`to_codes` convert between the two (NO_NODE stays NO_NODE in both).

A serving sector (a BS's sector index ``0..S−1``) is :data:`NO_SECTOR` on the HAPS or without a node.
"""

from __future__ import annotations

from typing import Final

import numpy as np

#: The HAPS's node code.
HAPS: Final[int] = -1
#: No serving node (outage, or a UAV that stopped flying).
NO_NODE: Final[int] = -2
#: No serving sector (on the HAPS, or no node).
NO_SECTOR: Final[int] = -1


def haps_slot(n_bs: int) -> int:
    """Index of the HAPS in a loads array of B+1 entries (the BSs first)."""
    return n_bs


def to_slots(codes: np.ndarray, n_bs: int) -> np.ndarray:
    """Node codes (any shape) → loads-layout slots: HAPS → B, BSs and NO_NODE unchanged (int64)."""
    c = np.asarray(codes, dtype=np.int64)
    return np.where(c == HAPS, haps_slot(n_bs), c)


def to_codes(slots: np.ndarray, n_bs: int) -> np.ndarray:
    """Loads-layout slots (any shape) → node codes: B → HAPS, BSs and NO_NODE unchanged (int64)."""
    s = np.asarray(slots, dtype=np.int64)
    return np.where(s == haps_slot(n_bs), HAPS, s)


def node_code(slot: int, n_bs: int) -> int:
    """One slot as its node code."""
    return HAPS if slot == haps_slot(n_bs) else int(slot)


def is_bs(codes: np.ndarray) -> np.ndarray:
    """(…) bool: the node is a terrestrial BS."""
    return np.asarray(codes) >= 0


def node_label(code: int | None) -> str:
    """Short lowercase name of a node code: ``bs<b>``, ``haps`` or ``none`` (None is read as NO_NODE)."""
    if code is None or code == NO_NODE:
        return "none"
    return "haps" if code == HAPS else f"bs{int(code)}"
