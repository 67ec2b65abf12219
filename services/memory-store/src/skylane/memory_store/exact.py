"""Exact Euclidean top-K for one pool: a float16 scan for candidates, then an exact re-rank.

A float32 flat scan of 100k records of dimension 22 reads 8.8 MB per query and costs ~0.75 ms on one
core (FAISS ``IndexFlatL2``, nq = 1); the same scan over float16 codes padded to a multiple of 8 (FAISS's
SIMD path) costs about half (bench/memory.py). The float16 distances are approximate, so the scan only
proposes candidates; the answer is decided by :func:`distances` over the stored float32 vectors, and the
candidate set provably holds every record the exact answer can contain:

* ``e`` is the largest reconstruction error ‖x − x̃‖ over the pool (measured on every insert from the
  codes FAISS stored), so for any query |d(q, x) − d(q, x̃)| ≤ e (triangle inequality);
* the k-th smallest approximate distance ``a_k`` bounds the exact k-th distance: d_k ≤ a_k + e;
* so a record of the exact top-K (ties at the k-th distance included) has an approximate distance of at
  most a_k + 2e. The scan asks for more candidates until its last one lies beyond that bound (or it has
  them all), and every candidate within it is re-ranked exactly.

Both bounds carry a relative slack (``_RHO``, far above float32 rounding of the scan's sums) and an
absolute one (float32 underflow of tiny squared differences). Pools of at most ``SMALL_POOL`` records skip
the scan: :func:`distances` over all of them is cheaper than two passes there.

Exact means: the K records with the smallest (:func:`distances`, insertion seq), the order the store
answers in. ``IndexFlatL2`` ranks by its float32 sums instead, which can only differ on distances equal to
~1e-6 relative; exact duplicates tie in both and go by insertion order (tested against it).
"""

from __future__ import annotations

import math

import faiss
import numpy as np

#: Pools up to this size are answered by one exact pass over all their vectors (no scan).
SMALL_POOL = 64
#: Candidates the first scan asks for beyond K; widened ×4 while the bound is not yet covered.
EXTRA_CANDIDATES = 16
_RHO = 1e-4
_ABS = 1e-18


def distances(vecs: np.ndarray, q: np.ndarray) -> np.ndarray:
    """‖v − q‖₂ per row, in float64 from the float32 values: the distance every answer is ranked by.

    Row by row the same number whichever other rows are in ``vecs`` (tested), so a candidate's distance
    does not depend on which candidates came with it.
    """
    diff = vecs.astype(np.float64) - q.astype(np.float64)
    return np.sqrt(np.einsum("ij,ij->i", diff, diff))


class ExactIndex:
    """Exact top-K over a growing pool: float32 vectors (the truth) and their float16 codes (the scan)."""

    def __init__(self, dim: int) -> None:
        self.d = dim
        self._pad = -dim % 8  # FAISS's SIMD distance loops want a multiple of 8 components
        self._sq = faiss.IndexScalarQuantizer(dim + self._pad, faiss.ScalarQuantizer.QT_fp16, faiss.METRIC_L2)
        self._vecs = np.empty((0, dim), dtype=np.float32)
        self._n = 0
        self.err = 0.0
        """Largest ‖x − x̃‖ over the pool (x̃: what the float16 code decodes to), in float64."""

    @property
    def ntotal(self) -> int:
        return self._n

    @property
    def vectors(self) -> np.ndarray:
        """The stored float32 vectors in insertion order (a view; do not write to it)."""
        return self._vecs[: self._n]

    def _padded(self, x: np.ndarray) -> np.ndarray:
        if not self._pad:
            return x
        out = np.zeros((len(x), self.d + self._pad), dtype=np.float32)  # np.pad costs ~20 µs a call
        out[:, : self.d] = x
        return out

    def add(self, vecs: np.ndarray) -> None:
        vecs = np.ascontiguousarray(vecs, dtype=np.float32)
        if vecs.ndim != 2 or vecs.shape[1] != self.d:
            raise ValueError(f"expected vectors of dimension {self.d}, got shape {vecs.shape}")
        if not len(vecs):
            return
        padded = self._padded(vecs)
        codes = self._sq.sa_encode(padded)
        back = self._sq.sa_decode(codes).astype(np.float64)
        err = float(np.sqrt(np.max(np.einsum("ij,ij->i", back - padded, back - padded))))
        self._sq.add(padded)
        self.err = max(self.err, err)
        n = self._n + len(vecs)
        if n > len(self._vecs):
            grown = np.empty((max(1024, 2 * n), self.d), dtype=np.float32)
            grown[: self._n] = self._vecs[: self._n]
            self._vecs = grown
        self._vecs[self._n : n] = vecs
        self._n = n

    def search(self, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(seqs, distances) of the ``min(k, ntotal)`` nearest records, nearest first, ties by seq.
        ``q`` is one float32 vector of shape (1, d)."""
        n = self._n
        cand = np.arange(n) if n <= SMALL_POOL or k >= n else self._candidates(q, k)
        dist = distances(self._vecs[cand], q)
        if len(cand) > 4 * k:
            # argpartition splits ties at the k-th distance arbitrarily: keep all of them for the sort
            kth = dist[np.argpartition(dist, k - 1)[:k]].max()
            keep = dist <= kth
            cand, dist = cand[keep], dist[keep]
        order = np.lexsort((cand, dist))[:k]
        return cand[order], dist[order]

    def _candidates(self, q: np.ndarray, k: int) -> np.ndarray:
        n, e = self._n, self.err
        qp = self._padded(q)
        kk = min(n, k + EXTRA_CANDIDATES)
        while True:
            d2, ids = self._sq.search(qp, kk)
            row = d2[0].astype(np.float64)  # ascending
            upper = math.sqrt(max(row[k - 1], 0.0)) * (1 + _RHO) + e + _ABS  # ≥ the exact k-th distance
            bound = (upper * (1 + _RHO) + e) * (1 + _RHO) + _ABS  # ≥ any such record's approximate distance
            if not math.isfinite(bound):  # a code overflowed float16 (|x| > 65504): no bound, re-rank all
                return np.arange(n)
            if kk == n or row[kk - 1] > bound * bound:
                return ids[0][row <= bound * bound]
            kk = min(n, 4 * kk)
