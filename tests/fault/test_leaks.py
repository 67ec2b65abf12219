"""No leaks over episodes (issue 18, item 8): the short run of bench/leaks.py (every service a process,
episodes through the REST API, recorded); the 50-episode run is ``.venv/bin/python bench/leaks.py``."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("leaks", Path(__file__).parents[2] / "bench" / "leaks.py")
leaks = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(leaks)

pytestmark = pytest.mark.slow


def test_gateway_and_sim_stay_flat_over_episodes(tmp_path: Path) -> None:
    report = leaks.run(12, tmp_path, warmup=1, progress=False)
    assert all(r["state"] == "completed" for r in report["rows"])
    for svc, g in report["growth"].items():
        # threads: none kept per episode (was 4 Rerun threads an episode in the gateway); the bus and the API
        # start and end threads of their own meanwhile, so the count is compared at the end
        assert g["threads_last"] <= g["threads_after_warmup"] + 1, (svc, g)
        # memory: what the process holds within 10 % of the value after one warm-up episode (the sim grew 16-20 MB
        # an episode). RSS also counts the Zenoh shared-memory segments a process maps on first use (16 MiB pools,
        # not per episode: the sim maps a second one at its second episode), bounded here; docs/reliability.md
        assert g["rss_private_growth_pct"] < 10.0, (svc, g)
        assert g["rss_shmem_mb_last"] <= 3 * 17.5, (svc, g)


def test_consecutive_episodes_run_on_one_worker_thread_and_concurrent_ones_on_others() -> None:
    """The sim's episode workers (skylane.sim.service._Workers): the idle worker that finished last takes the next
    episode, so episodes one after the other reuse one thread's malloc arena; concurrent ones get their own."""
    import threading
    import time

    from skylane.sim.service import _Workers

    workers = _Workers(4)
    try:
        ran: list[str] = []

        def job(done: threading.Event, hold: threading.Event | None = None) -> None:
            ran.append(threading.current_thread().name)
            if hold is not None:
                hold.wait(5)
            done.set()

        for _ in range(5):  # one after the other
            done = threading.Event()
            workers.submit(job, done)
            assert done.wait(5)
            time.sleep(0.05)  # the worker is idle again just after the job returns
        assert len(set(ran)) == 1, ran
        ran.clear()
        hold, dones = threading.Event(), [threading.Event() for _ in range(4)]
        for d in dones:  # four at once: four threads
            workers.submit(job, d, hold)
        time.sleep(0.2)
        assert len(set(ran)) == 4, ran
        hold.set()
        assert all(d.wait(5) for d in dones)
    finally:
        workers.close()
