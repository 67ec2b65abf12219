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
        # memory: RSS within 10 % of the value after one warm-up episode (the sim grew 16-20 MB an episode), and
        # no Zenoh shared-memory pool (16 MiB, mapped whole) mapped after the warm-up: the gateway has none of its
        # own, else the sim would map it at its second episode; docs/reliability.md, "Leaks"
        assert g["rss_growth_pct"] < 10.0, (svc, g)
        assert g["shm_pools_last"] == g["shm_pools_after_warmup"], (svc, g)
    assert report["growth"]["gateway"]["shm_pools_last"] == 0, report["growth"]["gateway"]
    assert report["growth"]["sim"]["shm_pools_last"] == 1, report["growth"]["sim"]  # its own


def test_shm_pool_setting_reaches_zenoh() -> None:
    """BusSettings.shm_pool_mib is the session's transport-optimisation pool: Zenoh's default size, another size,
    or none (0, the gateway's: it sends only control messages)."""
    import json

    import zenoh

    from skylane.bus import BusSettings

    def pool(**kw) -> dict:
        cfg = zenoh.Config.from_json5(BusSettings(**kw).zenoh_json5())
        return json.loads(cfg.get_json("transport/shared_memory/transport_optimization"))

    default = json.loads(zenoh.Config().get_json("transport/shared_memory/transport_optimization"))
    assert pool() == default and default["enabled"] and default["pool_size"] == 16 << 20
    assert pool(shm_pool_mib=4)["pool_size"] == 4 << 20
    assert not pool(shm_pool_mib=0)["enabled"]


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
