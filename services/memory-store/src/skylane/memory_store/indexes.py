"""The memory store's per-pool vector indexes: which kind, with which parameters, and how one is built and grown.

Exact search (:class:`~skylane.memory_store.exact.ExactIndex`: an 8-bit integer scan for candidates, an exact
re-rank of every candidate the scan's error bound cannot rule out) is the default. The approximate FAISS
indexes (IVF-Flat, HNSW) are used only when asked for (``IndexParams.kind``; recall measured by
``bench/memory.py``); they are persisted beside the database (:mod:`.index_files`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import Enum

import faiss
import numpy as np

from .exact import ExactIndex

log = logging.getLogger("skylane.memory_store")


class IndexKind(str, Enum):
    flat = "flat"  # exact Euclidean top-K (the default; ExactIndex)
    ivf = "ivf"  # IVF-Flat, approximate; only by explicit config; pools below ivf_train_records stay flat
    hnsw = "hnsw"  # HNSW, approximate; only by explicit config


@dataclass(frozen=True)
class IndexParams:
    kind: IndexKind = IndexKind.flat
    hnsw_m: int = 32
    hnsw_ef_search: int = 64
    hnsw_ef_construction: int = 80
    ivf_nlist: int = 1024
    """IVF: number of cells (k-means centroids) a pool's vectors are partitioned into."""
    ivf_nprobe: int = 96
    """IVF: cells scanned per query. A query costs ~nlist + N·nprobe/nlist distance computations;
    recall rises with it (1.0 at nprobe = nlist). Chosen by measuring recall@5 at 1M (docs/memory.md)."""
    ivf_train_records: int = 65_536
    """IVF: a pool stays exact (flat) until it holds this many records, then k-means is trained once on its
    first ``ivf_train_records`` vectors (64 per cell at nlist 1024; FAISS wants ≥ 39) and it becomes IVF."""
    search_threads: int = 1
    """FAISS OpenMP threads. One query at a time gains nothing from more, and OpenMP spin-waiting on a
    busy 2-core machine made queries many times slower. Applied on every call:
    ``omp_set_num_threads`` only affects the calling thread, and queries arrive on the bus's threads."""
    cache_records: int = 200_000
    """Records kept in memory (LRU over all pools; ~2 KB each at dimension 22 with short texts, so ~400 MB
    at the default: 30 UAV pools of ~6.6k records each). A cached hit costs no SQLite read and no JSON
    decoding; inserts fill it at ~no cost (bench/memory.py measures both). 0: off."""
    checkpoint_records: int = 100_000
    """Persist an approximate index once it holds this many records more than its file, bounding what a
    restart after kill -9 has to append (HNSW adds ~4k records/s). 0: only on close / checkpoint()."""

    def __post_init__(self) -> None:
        if self.kind is IndexKind.ivf and self.ivf_train_records < self.ivf_nlist:
            raise ValueError(f"ivf_train_records ({self.ivf_train_records}) must be ≥ ivf_nlist ({self.ivf_nlist})")
        if min(self.ivf_nlist, self.ivf_nprobe, self.hnsw_m, self.hnsw_ef_search) < 1:
            raise ValueError("index parameters must be ≥ 1")


@dataclass
class PoolIndex:
    """A pool's index and its dimension; ``persisted``: the records the index file on disk covers (0: none)."""

    index: ExactIndex | faiss.Index
    dim: int
    persisted: int = 0


def is_approximate(idx: ExactIndex | faiss.Index) -> bool:
    return not isinstance(idx, ExactIndex)


def build(params: IndexParams, dim: int, vecs: np.ndarray) -> ExactIndex | faiss.Index:
    """A fresh index of the configured kind holding ``vecs`` (an IVF pool below its threshold: flat)."""
    p = params
    faiss.omp_set_num_threads(p.search_threads)
    if p.kind is IndexKind.hnsw:
        idx = faiss.IndexHNSWFlat(dim, p.hnsw_m)
        idx.hnsw.efConstruction = p.hnsw_ef_construction
    elif p.kind is IndexKind.ivf and len(vecs) >= p.ivf_train_records:
        # Trained on the first records, as when a growing pool crosses the threshold: the same index
        # whether it was grown insert by insert or rebuilt from SQLite.
        idx = faiss.IndexIVFFlat(faiss.IndexFlatL2(dim), dim, p.ivf_nlist, faiss.METRIC_L2)
        idx.train(vecs[: p.ivf_train_records])
    else:
        idx = ExactIndex(dim)
    configure(params, idx)
    if len(vecs):
        idx.add(vecs)
    return idx


def configure(params: IndexParams, idx: ExactIndex | faiss.Index) -> None:
    """Search-time knobs (not part of a persisted file's identity: they may change between runs)."""
    if isinstance(idx, faiss.IndexHNSW):
        idx.hnsw.efSearch = params.hnsw_ef_search
    elif isinstance(idx, faiss.IndexIVF):
        idx.nprobe = params.ivf_nprobe
        if idx.direct_map.no():  # hits' exact distances need the stored vectors back (reconstruct)
            idx.make_direct_map()


def add(params: IndexParams, p: PoolIndex, vecs: np.ndarray) -> None:
    """Append ``vecs`` to a pool's index; a pool that crosses the IVF threshold is converted once."""
    if params.kind is IndexKind.flat:  # exact pools only: no FAISS, no OpenMP
        p.index.add(vecs)
        return
    faiss.omp_set_num_threads(params.search_threads)
    if (
        params.kind is IndexKind.ivf
        and isinstance(p.index, ExactIndex)
        and p.index.ntotal + len(vecs) >= params.ivf_train_records
    ):
        # The pool crosses the IVF threshold: convert once, from the vectors the exact index holds.
        p.index = build(params, p.dim, np.concatenate([p.index.vectors, vecs]))
        log.info("pool converted to IVF", extra={"count": p.index.ntotal, "nlist": params.ivf_nlist})
    else:
        p.index.add(vecs)
