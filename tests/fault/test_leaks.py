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
    report = leaks.run(12, tmp_path, warmup=5, progress=False)
    assert all(r["state"] == "completed" for r in report["rows"])
    for svc, g in report["growth"].items():
        # threads: none kept per episode (was 4 Rerun threads an episode in the gateway); the bus and the API
        # start and end threads of their own meanwhile, so the count is compared at the end
        assert g["threads_last"] <= g["threads_after_warmup"] + 1, (svc, g)
        # memory: within 10 % of the value after the warm-up (the sim grew 16-20 MB an episode)
        assert g["rss_growth_pct"] < 10.0, (svc, g)
