"""The memory state an episode of a sweep starts from, so that results do not depend on the grid's order.

Without this, the agents' pools pile up across episodes and values of M, and an episode's retrievals
depend on which episodes ran before it in the same worker. Instead every episode gets new pools:

* ``warm`` (the default): a copy of the density's **warm-up memory**, a fixed snapshot built once by
  :func:`build_snapshot` (``skylane lab warmup``, or the sweep when it is missing) from warm-up episodes on
  seeds that are never evaluation seeds (:func:`skylane.lab.experiments.warmup_seed`), chained from empty
  pools. What an episode writes goes into its own copy and is dropped after it.
* ``fresh``: empty pools.

A snapshot is a JSONL file: a first line ``{"meta": …}`` (what built it), then one line per pool
``{"pool": …, "records": [MemoryRecord, …]}``; its identity is the SHA-256 of the file (16 hex digits).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skylane.cognition.memory import InProcessMemory
from skylane.schemas import MemoryRecord

SNAPSHOT_DIR = "memory"


class EpisodeMemory(InProcessMemory):
    """In-process pools that also keep what was written to them, per pool (to build a snapshot)."""

    def __init__(self) -> None:
        super().__init__()
        self.written: dict[str, list[MemoryRecord]] = {}

    def _insert(self, pool: str, records: list[MemoryRecord], new: np.ndarray | None) -> int:
        n = super()._insert(pool, records, new)  # what insert and insert_many store comes through here
        if records:
            self.written.setdefault(pool, []).extend(records)
        return n

    def clear(self, pool: str) -> None:
        super().clear(pool)
        self.written.pop(pool, None)

    @classmethod
    def copy_of(cls, base: InProcessMemory) -> EpisodeMemory:
        """New pools holding what ``base`` holds, none of it counted as written: the same records (shared,
        never modified) and a copy of each pool's embedding matrix, so that what the episode inserts never
        reaches ``base``. A copy of arrays instead of rebuilding them from the records' lists."""
        mem = cls()
        with base._lock:
            mem._vecs = {pool: vecs.copy() for pool, vecs in base._vecs.items()}
            mem._n = dict(base._n)
            mem._recs = {pool: list(recs) for pool, recs in base._recs.items()}
        return mem


@dataclass
class Snapshot:
    meta: dict[str, Any]
    pools: dict[str, list[MemoryRecord]] = field(default_factory=dict)
    sha: str = ""
    _base: EpisodeMemory | None = field(default=None, repr=False, compare=False)  # built on the first memory()

    @property
    def label(self) -> str:
        """What a record says it started from: ``warmup:<sha>``."""
        return f"warmup:{self.sha}"

    def memory(self) -> EpisodeMemory:
        """New pools holding the snapshot (the snapshot itself is never written to). The pools are built
        from the records once per snapshot object; every call after the first copies them."""
        if self._base is None:
            base = EpisodeMemory()
            for pool, recs in self.pools.items():
                InProcessMemory._insert(base, pool, recs, None)  # not counted as written by the episode
            self._base = base
        return EpisodeMemory.copy_of(self._base)

    def save(self, path: Path) -> Path:
        """Write atomically (temporary file, fsync, rename); sets :attr:`sha`."""
        path.parent.mkdir(parents=True, exist_ok=True)
        lines = [json.dumps({"meta": self.meta}, sort_keys=True)]
        for pool in sorted(self.pools):
            recs = ",".join(r.model_dump_json() for r in self.pools[pool])
            lines.append(f'{{"pool":{json.dumps(pool)},"records":[{recs}]}}')
        blob = ("\n".join(lines) + "\n").encode()
        tmp = path.with_suffix(path.suffix + f".tmp{os.getpid()}")
        with open(tmp, "wb") as fh:
            fh.write(blob)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        self.sha = hashlib.sha256(blob).hexdigest()[:16]
        return path


def load_snapshot(path: Path) -> Snapshot:
    blob = Path(path).read_bytes()
    lines = blob.decode().splitlines()
    try:
        meta = json.loads(lines[0])["meta"]
        pools: dict[str, list[MemoryRecord]] = {}
        for line in lines[1:]:
            d = json.loads(line)
            pools[d["pool"]] = [MemoryRecord.model_validate(r) for r in d["records"]]
    except (IndexError, KeyError, ValueError) as exc:
        raise ValueError(f"{path}: not a memory snapshot ({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
    return Snapshot(meta=meta, pools=pools, sha=hashlib.sha256(blob).hexdigest()[:16])


def snapshot_path(results_dir: Path, n_uavs: int) -> Path:
    return Path(results_dir) / SNAPSHOT_DIR / f"warmup-M{n_uavs}.jsonl"


def install(stack, mem: InProcessMemory) -> None:
    """Give the stack's agent host and meta-controller the pools ``mem`` for the next episode."""
    stack["uav-agent"].host.memory = mem
    if "haps-meta" in stack.running:
        stack["haps-meta"].controller.memory = mem
