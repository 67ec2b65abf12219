"""The directive epochs of an episode's UAVs: Algorithm 2's reflection and memory bookkeeping.

A UAV's *epoch* runs from one directive to the next. Per row it holds T(o) of the observation the directive
was decided on (the features, and their text as memory records store it), φ(o), the action as text, the
tick it began, the sum and count of the reward vectors booked into it, and whether it has reflected.

Every tick the reward vectors of the previous tick are booked into the epochs (:meth:`Epochs.book`); where
w·R < ρ_thresh the policy reflects, at most once per UAV and epoch (a collision lasting many ticks costs one
reflection), and the record (o, a, R, o', c) with the correction note c goes to memory. An epoch without
reflection becomes a positive exemplar (c = ∅, its mean reward vector) when the next directive closes it,
or when the episode ends (:meth:`Epochs.closed_records`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydantic import TypeAdapter

from skylane.cognition.policy import ReflectionContext, UavPolicy
from skylane.cognition.reports import Reports
from skylane.schemas import MemoryRecord

from .host_kernel import book_rows

_RECORDS = TypeAdapter(list[MemoryRecord])


def pool_of(uav_id: int) -> str:
    """The memory pool of a UAV (its agent id)."""
    return f"uav-{uav_id}"


class Epochs:
    """The current directive epoch of each row."""

    def __init__(self) -> None:
        self.feat: list[dict[str, str] | None] = []  # T(o) of the epoch's decision; None before the first
        self.text: list[str] = []  # features_text(feat): T(o) as its memory records store it
        self.emb: list[np.ndarray | None] = []  # φ(o)
        self.action: list[str] = []  # the directive, as text
        self.tick = np.zeros(0, dtype=np.int64)  # tick the epoch began; −1 before the first
        self.rsum = np.zeros((0, 4))  # sum of the reward vectors booked into it
        self.n = np.zeros(0, dtype=np.int64)  # how many
        self.reflected = np.zeros(0, dtype=bool)

    def grow(self, k: int) -> None:
        """Rows for ``k`` more UAVs, no epoch yet."""
        self.feat += [None] * k
        self.text += [""] * k
        self.emb += [None] * k
        self.action += [""] * k
        self.tick = np.concatenate([self.tick, np.full(k, -1, dtype=np.int64)])
        self.rsum = np.vstack([self.rsum, np.zeros((k, 4))])
        self.n = np.concatenate([self.n, np.zeros(k, dtype=np.int64)])
        self.reflected = np.concatenate([self.reflected, np.zeros(k, dtype=bool)])

    def begin(self, i: int, feat: dict[str, str], text: str, emb: np.ndarray, k: int) -> None:
        """Row ``i`` starts a new epoch at tick ``k`` on the observation of T(o) ``feat`` and φ(o) ``emb``."""
        self.feat[i], self.text[i], self.emb[i], self.tick[i] = feat, text, emb, k
        self.rsum[i], self.n[i], self.reflected[i] = 0.0, 0, False

    def book(
        self,
        rr: np.ndarray,
        r: np.ndarray,
        uav_ids: list[int],
        next_texts: Callable[[list[int]], list[str]],
        k: int,
        *,
        w: np.ndarray,
        rho: float,
        policy: UavPolicy,
        reports: Reports,
    ) -> dict[str, list[MemoryRecord]]:
        """Add the reward vectors ``r`` (n, 4) of rows ``rr`` (UAVs ``uav_ids``) to their epochs; reflect, once
        per epoch, where w·R < ``rho``. ``next_texts(bs)``: T(o') now of the UAVs at indices ``bs`` (the o' of
        their memory records; "" when there is none), asked once for all that reflect. Returns the
        reflections' memory records per pool."""
        scalar = r @ w
        bad = np.empty(len(rr), dtype=np.int64)
        bad = bad[: book_rows(rr, r, scalar, rho, self.tick, self.rsum, self.n, self.reflected, bad)]
        records: dict[str, list[MemoryRecord]] = {}
        if not len(bad):
            return records
        bs = bad.tolist()
        for b, o_next in zip(bs, next_texts(bs), strict=True):
            i, uav = int(rr[b]), uav_ids[b]
            ctx = ReflectionContext(
                tier="uav",
                agent_id=pool_of(uav),
                tick=max(k - 1, 0),
                features=self.feat[i],
                action=self.action[i],
                reward=r[b].tolist(),
                scalar_reward=float(scalar[b]),
            )
            note = reports.reflect(policy, ctx)
            self.reflected[i] = True
            records.setdefault(pool_of(uav), []).append(
                MemoryRecord(
                    embedding=self.emb[i].tolist(),
                    observation=self.text[i],
                    action=self.action[i],
                    reward=r[b].tolist(),
                    next_observation=o_next,
                    correction=note,
                    episode_id=reports.episode_id,
                    tick=ctx.tick,
                )
            )
        return records

    def closed_records(
        self, rows: list[int], uav_ids: list[int], episode_id: str, next_texts: list[str] | None
    ) -> dict[str, list[MemoryRecord]]:
        """The memory records of the epochs of ``rows`` that end now and had no reflection (positive
        exemplars: the mean reward vector, c = ∅), per pool. ``next_texts[j]``: T(o') of ``rows[j]``, or None
        when the epochs end with the episode (no next observation)."""
        rr = np.asarray(rows, dtype=np.int64)
        # the closing epochs (no reflection, rewards booked; a decision made: below) and their mean rewards,
        # as array operations over the rows (an LLM tick closes every UAV's epoch)
        ends = ~self.reflected[rr] & (self.n[rr] != 0)
        feat = self.feat
        js = [j for j, i in zip(np.flatnonzero(ends).tolist(), rr[ends].tolist(), strict=True) if feat[i] is not None]
        if not js:
            return {}
        ri = rr[js]
        means = (self.rsum[ri] / self.n[ri][:, None]).tolist()
        ticks = self.tick[ri].tolist()
        ii = ri.tolist()
        embs = np.asarray([self.emb[i] for i in ii]).tolist()  # one conversion for the tick's records
        text, action = self.text, self.action
        # one validation of the tick's records (cheaper than a constructor per record)
        recs = _RECORDS.validate_python(
            [
                {
                    "embedding": e,
                    "observation": text[i],
                    "action": action[i],
                    "reward": mean,
                    "next_observation": next_texts[j] if next_texts is not None else "",
                    "episode_id": episode_id,
                    "tick": tick,
                }
                for j, i, e, mean, tick in zip(js, ii, embs, means, ticks, strict=True)
            ]
        )
        records: dict[str, list[MemoryRecord]] = {}
        for i, rec in zip(ii, recs, strict=True):
            records.setdefault(pool_of(uav_ids[i]), []).append(rec)
        return records
