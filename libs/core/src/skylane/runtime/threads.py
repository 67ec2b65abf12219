"""Threads of the native numeric libraries a service process loads.

Skylane's matrices are small (30 UAVs × 128 units): a BLAS product that OpenBLAS splits over a second
thread (e.g. the DDQN's rows × 128 × 128 layer) finds that thread asleep between ticks. The thread count
is part of a run's identity: with 2 threads the DDQN's float32 Q values differ from 1 thread's in the last
bits from 32 rows on (up to ~6e-5 at 1000 rows; `bench/blas_threads.py` prints it per batch size), so
lockstep results are reproducible from (config, seed) under the default of 1 thread that every service
sets when it starts (``ServiceSettings.blas_threads``, ``SKYLANE_BLAS_THREADS``).
``SKYLANE_BLAS_THREADS=0 .venv/bin/python bench/loop.py`` runs the library's default for a speed comparison; in
paired runs of the one-process loop the difference was within the machine's noise, slightly in favour of
one thread. torch's own threads are pinned by the DDQN (``DdqnConfig.torch_threads``) and FAISS's by the
memory-store (``search_threads``).
"""

from __future__ import annotations

import logging

from threadpoolctl import threadpool_limits

log = logging.getLogger("skylane.runtime")


def limit_blas_threads(n: int) -> None:
    """At most ``n`` threads in every BLAS library loaded now (numpy's OpenBLAS); 0 leaves them as they are.
    Process-wide and lasting; a library loaded later keeps its own default."""
    if n > 0:
        threadpool_limits(limits=n, user_api="blas")
        log.debug("BLAS threads limited", extra={"blas_threads": n})
