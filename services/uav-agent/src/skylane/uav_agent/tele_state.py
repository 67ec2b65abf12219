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

import numpy as np

from skylane.cognition.discretize import NO_NODE, batch_kinematics
from skylane.schemas import HAPS_NODE_ID, ObservationBatch, TeleAction, TeleKind

RATE_SCALE_BPS = 50e6


def tele_state_dim(n_bs: int) -> int:
    return 25 + 3 * n_bs


def n_tele_actions(n_bs: int) -> int:
    return 2 + n_bs


def _sinr_scale(x: np.ndarray) -> np.ndarray:
    """clip((x + 10) / 40, 0, 1), with NaN (no link, no reading) → 0: fmax/fmin skip NaN, np.clip costs 3 µs."""
    return np.fmin(np.fmax((x + 10.0) / 40.0, 0.0), 1.0)


def _column(values: list, fill: float) -> np.ndarray:
    """A per-UAV column of optional numbers as float64, None → ``fill``."""
    a = np.array(values, dtype=np.float64)  # None becomes NaN
    return np.where(np.isnan(a), fill, a)


def serving_nodes(batch: ObservationBatch) -> np.ndarray:
    """(n,) int64 serving node per UAV: BS index, HAPS_NODE_ID, or NO_NODE (−2) in outage."""
    return _column(batch.serving_node, float(NO_NODE)).astype(np.int64)


def _kinematic_scale(airspace_m: tuple[float, float, float]) -> np.ndarray:
    """Row 0..11 divisors: position / airspace extent, velocity / 20 m/s, attitude / (π/4), rates / 5 rad/s."""
    return np.concatenate([np.asarray(airspace_m, dtype=np.float64), [20.0] * 3, [math.pi / 4] * 3, [5.0] * 3])


def tele_states(
    batch: ObservationBatch,
    rpm: np.ndarray,
    offloaded: np.ndarray,
    *,
    n_bs: int,
    rpm_max: float,
    airspace_m: tuple[float, float, float],
    quota_per_node: int,
    kinematics: np.ndarray | None = None,
) -> np.ndarray:
    """(n, tele_state_dim(n_bs)) float32 for the n UAVs of the batch; rpm (n, 4); offloaded (n,) bool.

    ``kinematics``: the batch's position, velocity, attitude and body rates as (n, 12) float64, when the
    caller has converted them already (the host has); None converts them from the batch."""
    n = batch.n
    out = np.zeros((n, tele_state_dim(n_bs)), dtype=np.float32)
    if n == 0:
        return out
    if kinematics is None:
        kinematics = batch_kinematics(batch)
    out[:, 0:12] = kinematics / _kinematic_scale(airspace_m)
    out[:, 12:16] = np.asarray(rpm, dtype=np.float64) / rpm_max
    out[:, 16] = _sinr_scale(np.array(batch.sinr_db, dtype=np.float64))
    rates = np.array([batch.rate_bps, batch.weighted_rate_bps], dtype=np.float64).T
    out[:, 17:19] = np.nan_to_num(rates) / RATE_SCALE_BPS
    node = serving_nodes(batch)
    # one-hot column: BS b → b, HAPS → B, outage → B+1
    col = np.where(node == HAPS_NODE_ID, n_bs, np.where(node < 0, n_bs + 1, np.minimum(node, n_bs + 1)))
    out[np.arange(n), 19 + col] = 1.0
    base = 19 + n_bs + 2
    if batch.has_hints:
        out[:, base : base + n_bs] = _sinr_scale(hint_sinr(batch, n_bs))
        out[:, base + n_bs] = _sinr_scale(np.array(batch.haps_sinr_db, dtype=np.float64))  # None → 0 as −40 dB
        loads = np.asarray(_fit(batch.node_loads or [], n_bs + 1, 0.0), dtype=np.float64)
        out[:, base + n_bs + 1 : base + 2 * n_bs + 2] = loads / quota_per_node
        out[:, -1] = 1.0
    out[:, -2] = offloaded
    return out


def hint_sinr(batch: ObservationBatch, n_bs: int, pad: float = -40.0) -> np.ndarray:
    """(n, B) best SINR per BS from the batch's hints, cut or padded with ``pad`` dB to B columns."""
    rows = batch.best_sinr_db_per_bs or []
    if all(len(r) == n_bs for r in rows):
        return np.asarray(rows, dtype=np.float64).reshape(len(rows), n_bs)
    return np.asarray([_fit(r, n_bs, pad) for r in rows], dtype=np.float64).reshape(len(rows), n_bs)


def _fit(values: list, n: int, pad: float) -> list:
    """values cut or padded to n entries (a hint list that disagrees with B must not break the batch)."""
    v = list(values)[:n]
    return v + [pad] * (n - len(v))


def action_mask(batch: ObservationBatch, offloaded: np.ndarray, n_bs: int) -> np.ndarray:
    """(n, 2+B) bool: no 'handover' to the serving BS, no 'request HAPS' while on it or while offloaded."""
    mask = np.ones((batch.n, n_tele_actions(n_bs)), dtype=bool)
    node = serving_nodes(batch)
    on_bs = (node >= 0) & (node < n_bs)
    mask[np.flatnonzero(on_bs), 1 + node[on_bs]] = False
    mask[:, n_bs + 1] &= (node != HAPS_NODE_ID) & ~np.asarray(offloaded, dtype=bool)
    return mask


def action_table(n_bs: int) -> list[TeleAction]:
    """The 2+B TeleAction messages, indexed by action (shared, never mutated)."""
    return [
        TeleAction(),
        *(TeleAction(kind=TeleKind.handover, target_bs=b) for b in range(n_bs)),
        TeleAction(kind=TeleKind.request_haps),
    ]


def decode_actions(actions: np.ndarray, n_bs: int, table: list[TeleAction] | None = None) -> list[TeleAction]:
    """Action indices (n,) → TeleAction messages."""
    table = table or action_table(n_bs)
    return [table[a] for a in np.asarray(actions, dtype=np.int64).tolist()]
