"""The per-UAV state of one episode on an agent host: one row per UAV, in assignment order.

A row holds what the host keeps for a UAV between ticks that is not its directive epoch (that is
:mod:`.epochs`): its target, its latest kinematics, the directive it flies, whether the HAPS offloaded it,
the open tele transition of the DDQN (state, action and tick of its last tele decision), and under a joint
policy the intent it flies, the RPMs of its last tick and its open decision step.
"""

from __future__ import annotations

import numpy as np

from skylane.schemas import ObservationBatch, SemanticDirective

from .joint_state import joint_state_dim
from .tele_state import tele_state_dim


class Rows:
    """The rows of one episode. Grown by :meth:`grow` when the host is assigned more UAVs."""

    def __init__(self, n_bs: int) -> None:
        self.uav_ids: list[int] = []
        self.row: dict[int, int] = {}
        #: ``rows`` of a batch of every UAV, in order (the usual batch: compared by identity)
        self.all_rows = np.zeros(0, dtype=np.int64)
        self.targets = np.zeros((0, 3))
        self.kin = np.zeros((0, 12))  # position, velocity, attitude, body rates of the latest observation
        self.directive: list[SemanticDirective | None] = []
        self.offloaded = np.zeros(0, dtype=bool)
        # the open tele transition (s, a) of each row and the tick it was taken (−2: none)
        self.pend_s = np.zeros((0, tele_state_dim(n_bs)), dtype=np.float32)
        self.pend_a = np.zeros(0, dtype=np.int64)
        self.pend_tick = np.zeros(0, dtype=np.int64)
        # joint policy: the intent flown (−1: none yet), the RPMs of the last tick, and the open decision step
        # (state, action, reward-vector sum and ticks since the decision)
        self.intent = np.zeros(0, dtype=np.int64)
        self.last_rpm = np.zeros((0, 4))
        self.jp_s = np.zeros((0, joint_state_dim(n_bs)), dtype=np.float32)
        self.jp_a = np.zeros(0, dtype=np.int64)
        self.jp_r = np.zeros((0, 4))
        self.jp_n = np.zeros(0, dtype=np.int64)
        self.jp_open = np.zeros(0, dtype=bool)

    def __len__(self) -> int:
        return len(self.uav_ids)

    def grow(self, new: list[int], targets: np.ndarray) -> None:
        """Rows for the UAVs ``new`` (none of them present yet) with their ``targets`` (k, 3), in order."""
        k = len(new)
        self.uav_ids += new
        self.row = {u: i for i, u in enumerate(self.uav_ids)}
        self.all_rows = np.arange(len(self.uav_ids), dtype=np.int64)
        self.targets = np.vstack([self.targets, np.asarray(targets, dtype=np.float64)])
        self.kin = np.vstack([self.kin, np.zeros((k, 12))])
        self.directive += [None] * k
        self.offloaded = np.concatenate([self.offloaded, np.zeros(k, dtype=bool)])
        self.pend_s = np.vstack([self.pend_s, np.zeros((k, self.pend_s.shape[1]), dtype=np.float32)])
        self.pend_a = np.concatenate([self.pend_a, np.zeros(k, dtype=np.int64)])
        self.pend_tick = np.concatenate([self.pend_tick, np.full(k, -2, dtype=np.int64)])
        self.intent = np.concatenate([self.intent, np.full(k, -1, dtype=np.int64)])
        self.last_rpm = np.vstack([self.last_rpm, np.zeros((k, 4))])
        self.jp_s = np.vstack([self.jp_s, np.zeros((k, self.jp_s.shape[1]), dtype=np.float32)])
        self.jp_a = np.concatenate([self.jp_a, np.zeros(k, dtype=np.int64)])
        self.jp_r = np.vstack([self.jp_r, np.zeros((k, 4))])
        self.jp_n = np.concatenate([self.jp_n, np.zeros(k, dtype=np.int64)])
        self.jp_open = np.concatenate([self.jp_open, np.zeros(k, dtype=bool)])

    def of(self, uav_ids: list[int]) -> np.ndarray:
        """The rows of ``uav_ids`` (``all_rows`` itself for every UAV in order). KeyError: a UAV not here."""
        if uav_ids == self.uav_ids:  # the usual batch: every UAV of the host, in assignment order
            return self.all_rows
        return np.asarray([self.row[u] for u in uav_ids], dtype=np.int64)

    def set_kinematics(self, rows: np.ndarray, kin: np.ndarray) -> None:
        """The latest kinematics (len(rows), 12) of ``rows``; every row at once as a slice copy (a fancy-index
        store of all rows cost ~4× as much)."""
        if rows is self.all_rows:
            self.kin[:] = kin
        else:
            self.kin[rows] = kin

    def note_haps_directives(self, batch: ObservationBatch, rows: np.ndarray) -> None:
        """Keep each UAV's 'offloaded' flag from the HAPS directives in the batch (offload sets, recall clears)."""
        if batch.haps_directive is not None:
            for j, d in enumerate(batch.haps_directive):
                if d is not None:
                    self.offloaded[rows[j]] = d == "offload"
