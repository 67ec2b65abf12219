"""The tele selectors' input: state features s = f(o, a_mot, hints) for all UAVs of a host at once.

Layout of one row (``tele_state_dim(B) = 25 + 3·B`` floats, B = number of BSs):

=================  =====  ============================================================
position           3      x / airspace extent (each axis)
velocity           3      v / 20 m/s
attitude           3      roll, pitch, yaw / (π/4)
body rates         3      ω / 5 rad/s
a_mot              4      the decoder's RPMs / rpm_max (the paper's Q(o, a_mot, a))
serving link       3      clip((SINR+10)/40, 0, 1), rate / 50 Mb/s, WR / 50 Mb/s
serving one-hot    B+2    BS 0..B-1, HAPS, outage
BS SINR            B      per-BS best SINR, same scaling as the serving SINR (0 without hints)
HAPS SINR          1      same scaling (0 without hints)
node loads         B+1    UAVs per node / quota (0 without hints)
offloaded          1      1 while the HAPS has offloaded this UAV and not recalled it
hints present      1      1 when the batch carried TeleHints for this UAV
=================  =====  ============================================================

Actions (``n_tele_actions(B) = 2 + B``): 0 = stay, 1..B = handover to BS b−1, B+1 = request HAPS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from skylane.cognition.discretize import batch_kinematics
from skylane.schemas import ObservationBatch, TeleAction
from skylane.schemas.network import TELE_HANDOVER, TELE_REQUEST_HAPS, TELE_STAY
from skylane.schemas.nodes import HAPS, NO_NODE

RATE_SCALE_BPS = 50e6


def tele_state_dim(n_bs: int) -> int:
    return 25 + 3 * n_bs


def n_tele_actions(n_bs: int) -> int:
    return 2 + n_bs


def serving_nodes(batch: ObservationBatch) -> np.ndarray:
    """(n,) int64 serving node code per UAV (:mod:`skylane.schemas.nodes`: BS index, HAPS, NO_NODE)."""
    return batch.serving_node


@lru_cache(maxsize=8)
def _kinematic_scale(airspace_m: tuple[float, float, float]) -> np.ndarray:
    """Row 0..11 divisors: position / airspace extent, velocity / 20 m/s, attitude / (π/4), rates / 5 rad/s.
    Cached per airspace (shared, never mutated)."""
    return np.concatenate([np.asarray(airspace_m, dtype=np.float64), [20.0] * 3, [math.pi / 4] * 3, [5.0] * 3])


def tele_inputs(
    batch: ObservationBatch,
    rpm: np.ndarray,
    offloaded: np.ndarray,
    *,
    n_bs: int,
    rpm_max: float,
    airspace_m: tuple[float, float, float],
    quota_per_node: int,
    kinematics: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(states (n, tele_state_dim(n_bs)) float32, action mask (n, 2+B) bool) for the n UAVs of the batch;
    rpm (n, 4); offloaded (n,) bool. One compiled pass over the rows (:func:`.host_kernel.tele_rows`).

    ``kinematics``: the batch's position, velocity, attitude and body rates as (n, 12) float64, when the
    caller has converted them already (the host has); None converts them from the batch."""
    from .host_kernel import tele_rows

    n = batch.n
    states = np.zeros((n, tele_state_dim(n_bs)), dtype=np.float32)
    mask = np.empty((n, n_tele_actions(n_bs)), dtype=bool)
    if n == 0:
        return states, mask
    if kinematics is None:
        kinematics = batch_kinematics(batch)
    hints = batch.has_hints
    # One conversion for the five optional per-UAV numbers (None → NaN). Without hints the HAPS-SINR row is
    # never read: the SINR column stands in for it.
    haps = batch.haps_sinr_db if hints and batch.haps_sinr_db is not None else batch.sinr_db
    link = np.array([batch.sinr_db, batch.rate_bps, batch.weighted_rate_bps, batch.serving_node, haps], np.float64)
    if hints:
        best = hint_sinr(batch, n_bs)
        loads = _loads(batch.node_loads, n_bs)
    else:
        best, loads = _NO_HINTS, _NO_HINTS[0]
    tele_rows(
        kinematics, _kinematic_scale(tuple(airspace_m)), np.asarray(rpm, dtype=np.float64), float(rpm_max), link,
        np.asarray(offloaded, dtype=bool), n_bs, hints, best, loads, float(quota_per_node), RATE_SCALE_BPS,
        NO_NODE, HAPS, states, mask,
    )  # fmt: skip
    return states, mask


_NO_HINTS = np.zeros((1, 1))


def _loads(node_loads: np.ndarray | None, n_bs: int) -> np.ndarray:
    """(B+1,) float64 UAVs per node from the batch's column, cut or padded with 0 to B+1 entries."""
    if node_loads is not None and len(node_loads) == n_bs + 1:  # the usual case: one conversion
        return np.asarray(node_loads, dtype=np.float64)
    return np.asarray(_fit(node_loads if node_loads is not None else [], n_bs + 1, 0.0), np.float64)


def hint_sinr(batch: ObservationBatch, n_bs: int, pad: float = -40.0) -> np.ndarray:
    """(n, B) best SINR per BS from the batch's hints, cut or padded with ``pad`` dB to B columns."""
    rows = batch.best_sinr_db_per_bs
    if rows is None:
        return np.zeros((0, n_bs))
    if rows.shape[1] == n_bs:
        return rows
    return np.asarray([_fit(r, n_bs, pad) for r in rows.tolist()], dtype=np.float64).reshape(len(rows), n_bs)


def _fit(values: list, n: int, pad: float) -> list:
    """values cut or padded to n entries (a hint list that disagrees with B must not break the batch)."""
    v = list(values)[:n]
    return v + [pad] * (n - len(v))


@dataclass(frozen=True)
class TeleTable:
    """The tele columns of each action index: ``kind[a]``, ``target[a]`` (shared, never mutated)."""

    kind: np.ndarray  # (2+B,) int8 TELE_CODE
    target: np.ndarray  # (2+B,) int64: the BS for a handover, NO_NODE otherwise

    def columns(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tele_kind (n,), tele_target (n,)) of action indices (n,): one lookup each, new arrays."""
        a = np.asarray(actions, dtype=np.int64)
        return self.kind[a], self.target[a]


@lru_cache(maxsize=16)
def action_table(n_bs: int) -> TeleTable:
    """Action index → tele columns: 0 stay, 1..B handover to BS a−1, B+1 request HAPS."""
    kind = np.array([TELE_STAY, *[TELE_HANDOVER] * n_bs, TELE_REQUEST_HAPS], dtype=np.int8)
    target = np.array([NO_NODE, *range(n_bs), NO_NODE], dtype=np.int64)
    kind.flags.writeable = target.flags.writeable = False
    return TeleTable(kind, target)


def decode_actions(actions: np.ndarray, n_bs: int) -> list[TeleAction]:
    """Action indices (n,) → TeleAction objects (for clients and tests)."""
    kind, target = action_table(n_bs).columns(actions)
    return [TeleAction.of_codes(k, t) for k, t in zip(kind.tolist(), target.tolist(), strict=True)]
