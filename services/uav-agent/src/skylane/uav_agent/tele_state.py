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

from skylane.schemas import HAPS_NODE_ID, TeleAction, TeleKind, UavObservation
from skylane.schemas.agent import TeleHints

RATE_SCALE_BPS = 50e6


def tele_state_dim(n_bs: int) -> int:
    return 25 + 3 * n_bs


def n_tele_actions(n_bs: int) -> int:
    return 2 + n_bs


def _sinr_scale(x: np.ndarray) -> np.ndarray:
    return np.clip((x + 10.0) / 40.0, 0.0, 1.0)


def tele_states(
    observations: list[UavObservation],
    rpm: np.ndarray,
    hints: list[TeleHints] | None,
    offloaded: np.ndarray,
    *,
    n_bs: int,
    rpm_max: float,
    airspace_m: tuple[float, float, float],
    quota_per_node: int,
) -> np.ndarray:
    """(n, tele_state_dim(n_bs)) float32 for n observations; rpm (n, 4); offloaded (n,) bool."""
    n = len(observations)
    out = np.zeros((n, tele_state_dim(n_bs)), dtype=np.float32)
    if n == 0:
        return out
    kin = np.asarray(
        [(*o.position_m, *o.velocity_mps, *o.euler_rad, *o.angular_velocity_radps) for o in observations],
        dtype=np.float64,
    )
    out[:, 0:3] = kin[:, 0:3] / np.asarray(airspace_m)
    out[:, 3:6] = kin[:, 3:6] / 20.0
    out[:, 6:9] = kin[:, 6:9] / (math.pi / 4)
    out[:, 9:12] = kin[:, 9:12] / 5.0
    out[:, 12:16] = np.asarray(rpm, dtype=np.float64) / rpm_max
    link = np.asarray(
        [
            (
                np.nan if o.sinr_db is None else o.sinr_db,
                o.rate_bps or 0.0,
                o.weighted_rate_bps or 0.0,
                -2 if o.serving_node is None else o.serving_node,
            )
            for o in observations
        ],
        dtype=np.float64,
    )
    out[:, 16] = np.where(np.isnan(link[:, 0]), 0.0, _sinr_scale(np.nan_to_num(link[:, 0])))
    out[:, 17:19] = link[:, 1:3] / RATE_SCALE_BPS
    node = link[:, 3].astype(np.int64)
    # one-hot column: BS b → b, HAPS → B, outage → B+1
    col = np.where(node == HAPS_NODE_ID, n_bs, np.where(node < 0, n_bs + 1, np.minimum(node, n_bs + 1)))
    out[np.arange(n), 19 + col] = 1.0
    base = 19 + n_bs + 2
    if hints is not None:
        sinr = np.asarray([_fit(h.best_sinr_db_per_bs, n_bs, -40.0) for h in hints], dtype=np.float64)
        haps = np.asarray([-40.0 if h.haps_sinr_db is None else h.haps_sinr_db for h in hints], dtype=np.float64)
        loads = np.asarray([_fit(h.node_loads, n_bs + 1, 0.0) for h in hints], dtype=np.float64)
        out[:, base : base + n_bs] = _sinr_scale(sinr)
        out[:, base + n_bs] = _sinr_scale(haps)
        out[:, base + n_bs + 1 : base + 2 * n_bs + 2] = loads / quota_per_node
        out[:, -1] = 1.0
    out[:, -2] = np.asarray(offloaded, dtype=np.float32)
    return out


def _fit(values: list, n: int, pad: float) -> list:
    """values cut or padded to n entries (a hint list that disagrees with B must not break the batch)."""
    v = list(values)[:n]
    return v + [pad] * (n - len(v))


def action_mask(observations: list[UavObservation], offloaded: np.ndarray, n_bs: int) -> np.ndarray:
    """(n, 2+B) bool: no 'handover' to the serving BS, no 'request HAPS' while on it or while offloaded."""
    n = len(observations)
    mask = np.ones((n, n_tele_actions(n_bs)), dtype=bool)
    node = np.asarray([-2 if o.serving_node is None else o.serving_node for o in observations], dtype=np.int64)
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
