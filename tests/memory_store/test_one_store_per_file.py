"""One memory store per database file: the second stack's store refuses to start instead of wedging the first.

The reproduction of issue 17's defect 1: ``skylane up`` and then ``skylane episode run`` (processes) opened two
memory-stores on one ``memory.sqlite3``; each numbered records from its own in-memory count, so every insert
of the first failed with ``UNIQUE constraint failed: records.pool, records.seq`` once the second had written.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from memstore_helpers import REPO, ServiceProcess

from skylane.memory_store.store import MemoryStore, StoreInUse
from skylane.schemas import MemoryRecord


def recs(n: int, tag: str) -> list[MemoryRecord]:
    vecs = np.random.default_rng(ord(tag[0])).normal(size=(n, 4)).astype(np.float32)
    return [
        MemoryRecord(embedding=v.tolist(), observation=f"{tag}{i}", action="hold", reward=[0.0])
        for i, v in enumerate(vecs)
    ]


def test_a_second_store_on_the_same_file_is_refused_and_the_first_keeps_working(tmp_path) -> None:
    db = tmp_path / "memory.sqlite3"
    first = MemoryStore(db)
    first.insert("uav-0", recs(3, "a"))
    with pytest.raises(StoreInUse) as err:
        MemoryStore(db)
    msg = str(err.value)
    assert str(db) in msg and f"pid {os.getpid()}" in msg and "--data-dir" in msg
    assert len(msg.splitlines()) == 1
    # The refused store wrote nothing and took nothing: the first numbers on, and its index is whole.
    assert first.insert("uav-0", recs(2, "b")) == 5
    assert [h.record.observation for h in first.query("uav-0", first.export("uav-0")[1][4].embedding, 1)] == ["b1"]
    first.close()
    again = MemoryStore(db)  # closed: the file is free
    assert again.count("uav-0") == 5
    again.close()
    # Another file in the same directory is another store's.
    MemoryStore(tmp_path / "other.sqlite3").close()


_HOLDER = textwrap.dedent(
    """
    import sys, time
    from skylane.memory_store.store import MemoryStore
    s = MemoryStore(sys.argv[1])
    print("open", flush=True)
    time.sleep(60)
    """
)


def test_a_store_in_another_process_holds_the_file_until_it_dies(tmp_path) -> None:
    db = tmp_path / "memory.sqlite3"
    child = subprocess.Popen([sys.executable, "-c", _HOLDER, str(db)], stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "open"
        with pytest.raises(StoreInUse, match=f"pid {child.pid} "):
            MemoryStore(db)
        child.send_signal(signal.SIGKILL)  # no close, no cleanup: the kernel drops the lock with the process
        child.wait(10)
        store = MemoryStore(db)
        assert store.insert("haps", recs(2, "x")) == 2
        store.close()
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)


def test_a_second_memory_store_service_stops_at_start_naming_the_file(tmp_path, port, client_bus) -> None:
    db = tmp_path / "mem.sqlite3"
    first = ServiceProcess(db, port)
    first.start(client_bus)
    try:
        env = {
            **os.environ,
            "SKYLANE_MEMORY_STORE_DB_PATH": str(db),
            "SKYLANE_BUS_MODE": "peer",
            "SKYLANE_BUS_CONNECT": f'["tcp/127.0.0.1:{port}"]',
            "SKYLANE_INSTANCE": "second",
        }
        t0 = time.monotonic()
        cmd = [sys.executable, "-m", "skylane.memory_store"]
        out = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=60)
        assert out.returncode == 1 and time.monotonic() - t0 < 30
        last = out.stderr.strip().splitlines()[-1]  # the service's own words, after its JSON log lines
        assert last.startswith(f"memory database {db} is in use by another memory-store (pid {first.proc.pid} ")
        assert "--data-dir" in last and "Traceback" not in out.stderr
        assert client_bus.alive(f"skylane/alive/memory-store/test-{port}", timeout_s=1.0)  # the first serves on
    finally:
        first.stop()
