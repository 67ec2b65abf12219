"""Threads of the native numeric libraries a service process loads.

Skylane's matrices are small (30 UAVs × 128 units): a BLAS product that OpenBLAS splits over a second
thread (it does from m·n·k ≥ 4·65536 on, e.g. the DDQN's 30 × 128 × 128 layer) finds that thread asleep
between ticks; the results are the same either way (each element is summed by one thread).
``SKYLANE_BLAS_THREADS=0 .venv/bin/python bench/loop.py`` runs the library's default for comparison; in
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
