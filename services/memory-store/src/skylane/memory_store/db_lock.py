"""One store per database file: an exclusive ``flock`` on ``<db>.lock`` for as long as a store is open.

The kernel releases the lock when the process dies, kill -9 included. A store's indexes and sequence numbers
live in its own memory, so a second writer would collide on (pool, seq) and leave each store's index missing
the other's records: a second store on the same file refuses to open (:class:`StoreInUse`).
"""

from __future__ import annotations

import fcntl
import os
import socket
from typing import TextIO


class StoreInUse(RuntimeError):
    """The database file is open in another :class:`~skylane.memory_store.store.MemoryStore` (another stack's
    memory-store, or another store in this process). The message (one line: a launcher shows a service's last
    line) names the file, the holder and how to give a stack its own."""


def hold_exclusive(db_path: str) -> TextIO:
    """An exclusive, non-blocking ``flock`` on ``<db_path>.lock``, holding the holder's pid and host; the
    caller keeps the file open while it uses the database. Raises :class:`StoreInUse` when it is held."""
    lock_path = db_path + ".lock"
    fh = open(lock_path, "a+")  # noqa: SIM115 - held open for the store's life
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        holder = fh.read().strip() or "unknown holder"
        fh.close()
        raise StoreInUse(
            f"memory database {db_path} is in use by another memory-store ({holder}); give this stack its own: "
            "--data-dir DIR (skylane up / episode run) or SKYLANE_MEMORY_STORE_DB_PATH"
        ) from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
    fh.flush()
    return fh
