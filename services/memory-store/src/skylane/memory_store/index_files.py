"""The memory store's persisted index files: ``<db>.index/<pool>.faiss`` beside the SQLite file.

Only approximate indexes are persisted (they are slow to build: HNSW takes minutes at 1M records); the exact
one is rebuilt from SQLite at open. A file is a JSON header line (the build-time identity, the record count
it covers and a fingerprint of those records), then the FAISS serialization. The store writes it on close,
on :meth:`~skylane.memory_store.store.MemoryStore.checkpoint` and every ``checkpoint_records`` inserts; at
open a file that matches is loaded and the records SQLite holds beyond it are appended, and one that does
not match is rebuilt from SQLite and logged.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable
from pathlib import Path

import faiss
import numpy as np

from .indexes import IndexKind, IndexParams

log = logging.getLogger("skylane.memory_store")

#: Version of the persisted index file layout (a JSON header line, then the FAISS serialization).
FILE_FORMAT = 1


def index_file(index_dir: Path | None, pool: str) -> Path | None:
    """Where ``pool``'s index file lives (None: a store without files, ``":memory:"``)."""
    return None if index_dir is None else index_dir / f"{pool}.faiss"


def identity(params: IndexParams, dim: int) -> dict:
    """What a persisted index must match to be reused (build-time parameters only)."""
    build = {"hnsw_m": params.hnsw_m} if params.kind is IndexKind.hnsw else {"nlist": params.ivf_nlist}
    return {"format": FILE_FORMAT, "kind": params.kind.value, "dim": dim, **build}


def write(path: Path, header: dict, idx: faiss.Index) -> int:
    """Write ``idx`` after its ``header`` line, atomically (a kill during the write leaves the previous file
    intact); return the serialization's size in bytes."""
    blob = faiss.serialize_index(idx)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".faiss.tmp")
    with open(tmp, "wb") as f:
        f.write(json.dumps(header).encode() + b"\n")
        f.write(blob.tobytes())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return blob.nbytes


def read(path: Path, want: dict, n: int, fingerprint: Callable[[int], str]) -> tuple[faiss.Index, int]:
    """(the index in ``path``, the records it covers). ValueError (or any read error) when it does not match:
    built with another ``want`` identity, covering none or more than the ``n`` records SQLite holds, or other
    records than ``fingerprint(count)`` says SQLite holds."""
    raw = path.read_bytes()
    head, _, body = raw.partition(b"\n")
    header = json.loads(head)
    if {k: header.get(k) for k in want} != want:
        raise ValueError(f"built as {header}, configured as {want}")
    count = int(header["count"])
    if not 0 < count <= n:
        raise ValueError(f"covers {count} records, SQLite holds {n}")
    if header["fingerprint"] != fingerprint(count):
        raise ValueError("its records are not the ones SQLite holds")
    idx = faiss.deserialize_index(np.frombuffer(body, dtype=np.uint8))
    if idx.ntotal != count or idx.d != want["dim"]:
        raise ValueError(f"index holds {idx.ntotal} vectors of dimension {idx.d}")
    return idx, count
