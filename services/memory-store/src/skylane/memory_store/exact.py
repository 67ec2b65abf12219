"""Exact Euclidean top-K for one pool: an 8-bit integer scan for candidates, then an exact re-rank.

A float32 flat scan of 100k records of dimension 22 reads 8.8 MB per query (FAISS ``IndexFlatL2``, nq = 1;
bench/memory.py times it beside this index), FAISS's float16 scan half of that, and FAISS's own 8-bit
scalar quantizer has no fast path at dimension 22. Here every record is stored twice: its float32 vector (the
truth) and 8-bit codes on a grid shared by the pool, x̃_j = lo_j + s·c_j with one step ``s`` for all
dimensions and c_j ∈ 0..255. The query is put on the same grid (its integer codes may lie outside 0..255),
so ‖q̃ − x̃‖² = s²·Σ (cq_j − c_j)²: an integer sum, exact, computed in int32 by a numba kernel over blocks
of ``BLOCK`` records laid out dimension-major (the inner loop vectorizes; the query's codes are clipped so
that no sum can overflow). Only quantization needs a bound:

* ``err`` is the largest ‖x − x̃‖ over the pool's in-grid records (measured in float64 at insert) and e_q =
  ‖q − q̃‖ the query's, so for every record |d(q, x) − s·√D(x)| ≤ e_q + err (triangle inequality);
* the k-th smallest integer sum D_k bounds the exact k-th distance: d_k ≤ s·√D_k + e_q + err;
* so a record of the exact top-K (ties at the k-th distance included) has s·√D ≤ s·√D_k + 2(e_q + err):
  the scan keeps every record with D ≤ (√D_k + 2(e_q + err)/s)², each of them is re-ranked by its exact
  distance, and the K smallest (distance, insertion seq) are the answer.

The scan runs once: it keeps the K smallest sums seen so far, and a record is kept while D is within the
bound of the current k-th sum (which only shrinks, so nothing the final bound admits is dropped), then the
kept ones are filtered by the final bound; a block whose smallest sum exceeds the bound is passed over
without a test per record. All floating-point steps of the bound carry a relative slack ``_RHO`` (far above
float64 rounding) and the grid's reconstructions an absolute one (``_ABS`` × the grid's magnitude).

The grid is chosen from the pool's range (with a margin) once it outgrows ``SMALL_POOL``; a later record
that the grid cannot hold within its worst in-grid error (‖x − x̃‖ > √d·s/2, i.e. clipped) is an
*outlier*: kept out of ``err`` and re-ranked exactly on every query. Once outliers exceed
``max(MAX_OUTLIERS, n/64)`` the grid is rebuilt from the whole pool's range and every code re-encoded (the
data drifted). A pool whose grid cannot be built (no finite record, or a dimension beyond 33 025, where
an int32 sum could overflow) is re-ranked whole; a non-finite record is an outlier at distance inf.
Pools of at most ``SMALL_POOL`` records skip the scan.

Exact means: the K records with the smallest (:func:`distances`, insertion seq), the order the store
answers in. ``IndexFlatL2`` ranks by its float32 sums instead, which can only differ on distances equal to
~1e-6 relative; exact duplicates tie in both and go by insertion order (tested against it).

Not thread-safe (scratch buffers are reused between queries): the store calls it under its lock.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

#: Pools up to this size are answered by one exact pass over all their vectors (no scan).
SMALL_POOL = 64
#: Records per block of the code layout (dimension-major inside a block; 128 was the fastest of 32–256 in an
#: ad-hoc comparison at 100k records, not kept as a bench).
BLOCK = 128
#: Outliers (records the grid cannot hold) tolerated before the grid is rebuilt: max(this, n // 64).
MAX_OUTLIERS = 256
#: Fraction of the pool's span added on each side of the grid (later records may lie beyond).
_MARGIN = 0.125
_RHO = 1e-9
_ABS = 1e-9
_INT_MAX = np.iinfo(np.int32).max


@njit(cache=True)
def _distances_into(vecs, rows, q, out):
    """out[i] = ‖vecs[rows[i]] − q‖₂ in float64, summed over the dimensions in order: the one formula of a
    distance (a fixed order, so a row's value does not depend on which other rows are asked for)."""
    d = vecs.shape[1]
    for i in range(len(rows)):
        v = vecs[rows[i]]
        acc = 0.0
        for j in range(d):
            t = np.float64(v[j]) - np.float64(q[j])
            acc += t * t
        out[i] = math.sqrt(acc)


def distances(vecs: np.ndarray, q: np.ndarray) -> np.ndarray:
    """‖v − q‖₂ per row, in float64 from the float32 values: the distance every answer is ranked by.

    Row by row the same number whichever other rows are in ``vecs`` (tested), so a candidate's distance
    does not depend on which candidates came with it.
    """
    vecs = np.ascontiguousarray(vecs, dtype=np.float32)
    out = np.empty(len(vecs), dtype=np.float64)
    _distances_into(vecs, np.arange(len(vecs)), np.asarray(q, dtype=np.float32).reshape(-1), out)
    return out


@njit(cache=True)
def _encode(vecs, lo, s, codes, n0, errs):  # errs: out
    """Codes of ``vecs`` (records n0, n0 + 1, …) into the block layout; errs[i] = ‖x − x̃‖ in float64."""
    d = vecs.shape[1]
    for i in range(len(vecs)):
        r = n0 + i
        blk = codes[r // BLOCK]
        col = r % BLOCK
        acc = 0.0
        for j in range(d):
            x = np.float64(vecs[i, j])
            c = min(max(np.floor((x - lo[j]) / s + 0.5), 0.0), 255.0)
            blk[j, col] = np.uint8(c)
            t = x - (lo[j] + s * c)
            acc += t * t
        errs[i] = math.sqrt(acc)


@njit(cache=True)
def _encode_marked(vecs, lo, s, codes, n0, slack, worst, inside):
    """:func:`_encode`, then each record's bound on ‖x − x̃‖, (err + ``slack``)·(1 + ρ), marked in ``inside``
    (1 within ``worst``: in the grid; 0: an outlier). Returns (the largest in-grid bound, outliers) in one call
    (an LLM tick appends one record to each of tens of pools)."""
    errs = np.empty(len(vecs), dtype=np.float64)
    _encode(vecs, lo, s, codes, n0, errs)
    err, n_out = 0.0, 0
    for i in range(len(vecs)):
        e = (errs[i] + slack) * (1 + _RHO)
        if e <= worst:
            inside[n0 + i] = 1
            err = max(err, e)
        else:
            inside[n0 + i] = 0
            n_out += 1
    return err, n_out


@njit(cache=True)
def _threshold(dk, band):
    """Largest integer sum a top-K record can have when the k-th smallest sum is ``dk``."""
    t = (math.sqrt(np.float64(dk)) * (1 + _RHO) + band) ** 2 * (1 + _RHO)
    return _INT_MAX if t >= _INT_MAX else np.int32(t)


@njit(cache=True)
def _scan(codes, inside, n, qc, k, band, ids, sums, best):
    """Every in-grid record whose integer sum is within the bound of the k-th smallest one, into
    ``ids[:m]`` (ascending); returns m. Outliers (``inside`` 0) are left out: their clipped codes' sums
    have no error bound, so they must not set the k-th sum either."""
    d = codes.shape[1]
    best[:k] = _INT_MAX
    thr = _INT_MAX
    m = 0
    acc = np.empty(BLOCK, dtype=np.int32)
    for b in range((n + BLOCK - 1) // BLOCK):
        blk = codes[b]
        for i in range(BLOCK):
            acc[i] = 0
        for j in range(d):
            qj = qc[j]
            row = blk[j]
            for i in range(BLOCK):  # the hot loop: vectorized (int32 lanes)
                t = np.int32(row[i]) - qj
                acc[i] += t * t
        low = acc[0]
        for i in range(BLOCK):
            low = min(low, acc[i])
        if low > thr:  # most blocks once K sums are known: no record-by-record branch
            continue
        base = b * BLOCK
        for i in range(min(BLOCK, n - base)):
            a = acc[i]
            if a > thr or not inside[base + i]:
                continue
            ids[m] = base + i
            sums[m] = a
            m += 1
            if a < best[k - 1]:
                pos = k - 1
                while pos > 0 and best[pos - 1] > a:
                    best[pos] = best[pos - 1]
                    pos -= 1
                best[pos] = a
                if best[k - 1] < _INT_MAX:
                    thr = _threshold(best[k - 1], band)
    w = 0
    for r in range(m):
        if sums[r] <= thr:
            ids[w] = ids[r]
            w += 1
    return w


@njit(cache=True)
def _query_codes(q, lo, s, clip, qc):
    """The query's codes on the grid (clipped to ``clip`` around it) and e_q = ‖q − q̃‖ in float64."""
    acc = 0.0
    for j in range(len(q)):
        x = np.float64(q[j])
        c = min(max(np.floor((x - lo[j]) / s + 0.5), -clip), 255.0 + clip)
        qc[j] = np.int32(c)
        t = x - (lo[j] + s * c)
        acc += t * t
    return math.sqrt(acc)


@njit(cache=True)
def _rerank(vecs, q, cand, k):
    """The ``k`` candidates (ascending seqs) with the smallest (distance, seq), nearest first."""
    dist = np.empty(len(cand), dtype=np.float64)
    _distances_into(vecs, cand, q, dist)
    order = np.argsort(dist, kind="mergesort")[:k]  # stable: ties stay in seq order
    return cand[order], dist[order]


@njit(cache=True)
def _rerank_all(vecs, n, q, k, dist, out_seqs, out_dist):
    """:func:`_rerank` of every record 0..n−1 into ``out_seqs[:m]`` / ``out_dist[:m]``; returns m = min(k, n).
    ``dist``: scratch of ≥ n float64 (no row list and no result arrays to allocate: a small pool's query)."""
    _distances_into_all(vecs, n, q, dist)
    order = np.argsort(dist[:n], kind="mergesort")[:k]  # stable: ties stay in seq order
    m = len(order)
    for i in range(m):
        out_seqs[i] = order[i]
        out_dist[i] = dist[order[i]]
    return m


@njit(cache=True)
def _distances_into_all(vecs, n, q, out):
    """:func:`_distances_into` of rows 0..n−1 (the same formula, the same order of the sum)."""
    d = vecs.shape[1]
    for i in range(n):
        v = vecs[i]
        acc = 0.0
        for j in range(d):
            t = np.float64(v[j]) - np.float64(q[j])
            acc += t * t
        out[i] = math.sqrt(acc)


@njit(cache=True)
def _search(codes, inside, vecs, n, q, lo, s, clip, err, scale, k, outliers, ids, sums, best, qc):
    e_q = _query_codes(q, lo, s, clip, qc)
    slack = _ABS * scale
    band = 2.0 * ((e_q + slack) * (1 + _RHO) + err) * (1 + _RHO) / s
    m = _scan(codes, inside, n, qc, k, band, ids, sums, best)
    cand = np.unique(np.concatenate((ids[:m], outliers))) if len(outliers) else ids[:m].copy()
    seqs, dist = _rerank(vecs, q, cand, k)
    return seqs, dist, len(cand)


class ExactIndex:
    """Exact top-K over a growing pool: float32 vectors (the truth) and their 8-bit codes (the scan)."""

    def __init__(self, dim: int) -> None:
        self.d = dim
        # The query's codes may leave the grid by this much and a sum still fit in int32: |cq − c| ≤ 255 + clip
        self._clip = math.isqrt((2**31 - 1) // dim) - 255  # < 0 beyond dimension 33 025: no scan
        self._vecs = np.empty((0, dim), dtype=np.float32)
        self._codes = np.zeros((0, dim, BLOCK), dtype=np.uint8)
        self._inside = np.zeros(0, dtype=np.uint8)  # 1: the record's code is within err of it (not an outlier)
        self._n = 0
        self._lo = np.zeros(dim, dtype=np.float64)
        self._s = 1.0
        self._scale = 1.0  # magnitude of the grid's values: the absolute slack of its reconstructions
        self._gridded = False  # the grid is built once the pool outgrows SMALL_POOL (no scan below)
        self._grid_ok = False
        self._out: list[int] = []
        self._outliers = np.empty(0, dtype=np.int64)
        self.err = 0.0
        """Largest ‖x − x̃‖ over the pool's in-grid records (x̃: what the code decodes to), in float64."""
        self.last_candidates = 0
        """Records the last scanned search re-ranked exactly (bench/memory.py reports them)."""
        self._ids = np.empty(0, dtype=np.int64)
        self._sums = np.empty(0, dtype=np.int32)
        self._best = np.empty(0, dtype=np.int32)
        self._qc = np.empty(dim, dtype=np.int32)
        self._dist = np.empty(0, dtype=np.float64)  # scratch of a whole-pool re-rank
        self._out_seqs = np.empty(0, dtype=np.int64)
        self._out_dist = np.empty(0, dtype=np.float64)

    @property
    def ntotal(self) -> int:
        return self._n

    @property
    def vectors(self) -> np.ndarray:
        """The stored float32 vectors in insertion order (a view; do not write to it)."""
        return self._vecs[: self._n]

    @property
    def outliers(self) -> int:
        return len(self._out)

    def add(self, vecs: np.ndarray) -> None:
        vecs = np.ascontiguousarray(vecs, dtype=np.float32)
        if vecs.ndim != 2 or vecs.shape[1] != self.d:
            raise ValueError(f"expected vectors of dimension {self.d}, got shape {vecs.shape}")
        if not len(vecs):
            return
        n0, n = self._n, self._n + len(vecs)
        if n > len(self._vecs):
            grown = np.empty((max(1024, 2 * n), self.d), dtype=np.float32)
            grown[:n0] = self._vecs[:n0]
            self._vecs = grown
            codes = np.zeros((len(grown) // BLOCK + 1, self.d, BLOCK), dtype=np.uint8)
            codes[: len(self._codes)] = self._codes
            self._codes = codes
            inside = np.zeros(len(grown), dtype=np.uint8)
            inside[:n0] = self._inside[:n0]
            self._inside = inside
            self._ids, self._sums = np.empty(len(grown), dtype=np.int64), np.empty(len(grown), dtype=np.int32)
        self._vecs[n0:n] = vecs
        self._n = n
        if not self._gridded:
            if n > SMALL_POOL:
                self._grid(self.vectors)
        elif self._grid_ok:
            self._encode(n0, vecs)
            if len(self._out) > max(MAX_OUTLIERS, n // 64):
                self._grid(self.vectors)

    def _grid(self, vecs: np.ndarray) -> None:
        """A grid over the range of ``vecs``' finite rows with a margin, and every stored record re-encoded on
        it. A non-finite row (a store inserts none; one written before it checked could be loaded) cannot be on
        any grid: it is an outlier, re-ranked exactly (at distance inf), and the pool keeps its scan."""
        finite = np.isfinite(vecs).all(axis=1)
        rows = vecs if finite.all() else vecs[finite]
        if len(rows):
            lo, hi = rows.min(axis=0).astype(np.float64), rows.max(axis=0).astype(np.float64)
        else:
            lo = hi = np.full(self.d, np.inf)
        span = float(np.max(hi - lo)) if len(rows) else np.inf
        self._gridded = True
        self._grid_ok = bool(np.isfinite(lo).all() and np.isfinite(hi).all() and span < 1e300 and self._clip >= 0)
        self.err, self._out = 0.0, []
        if not self._grid_ok:  # no grid: every query re-ranks the whole pool
            self._outliers = np.empty(0, dtype=np.int64)
            return
        span = span or 1.0  # every record identical in every dimension: any step holds them exactly
        self._lo = lo - _MARGIN * span
        self._s = span * (1 + 2 * _MARGIN) / 255
        self._scale = float(np.max(np.abs(self._lo))) + 256 * self._s
        self._encode(0, self.vectors)

    def _encode(self, n0: int, vecs: np.ndarray) -> None:
        worst = math.sqrt(self.d) * self._s / 2 * (1 + 1e-6)  # the largest error of a record inside the grid
        err, n_out = _encode_marked(vecs, self._lo, self._s, self._codes, n0, _ABS * self._scale, worst, self._inside)
        if n_out:
            self._out += (n0 + np.flatnonzero(self._inside[n0 : n0 + len(vecs)] == 0)).tolist()
            self._outliers = np.asarray(self._out, dtype=np.int64)
        if n_out < len(vecs):
            self.err = max(self.err, err)

    def search(self, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(seqs, distances) of the ``min(k, ntotal)`` nearest records, nearest first, ties by seq.
        ``q`` is one float32 vector of shape (1, d) or (d,)."""
        n = self._n
        q = np.asarray(q, dtype=np.float32).reshape(-1)
        if n <= SMALL_POOL or k >= n or not self._grid_ok:
            if len(self._dist) < n:
                self._dist = np.empty(len(self._vecs), dtype=np.float64)
            if len(self._out_seqs) < k:
                self._out_seqs, self._out_dist = np.empty(k, dtype=np.int64), np.empty(k, dtype=np.float64)
            m = _rerank_all(self._vecs, n, q, k, self._dist, self._out_seqs, self._out_dist)
            return self._out_seqs[:m].copy(), self._out_dist[:m].copy()
        if len(self._best) < k:
            self._best = np.empty(k, dtype=np.int32)
        seqs, dist, self.last_candidates = _search(
            self._codes, self._inside, self._vecs, n, q, self._lo, self._s, self._clip, self.err, self._scale, k,
            self._outliers, self._ids, self._sums, self._best, self._qc,
        )  # fmt: skip
        return seqs, dist


@functools.cache
def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel now, not in a pool's first query. Once a process."""
    x = np.random.default_rng(0).uniform(-1, 1, size=(2 * SMALL_POOL, 2)).astype(np.float32)
    idx = ExactIndex(2)
    idx.add(x[:SMALL_POOL])
    idx.add(x[SMALL_POOL:])
    idx.search(x[:1], 1)
    idx.search(x[:1], len(x))
    distances(x[:2], x[0])
