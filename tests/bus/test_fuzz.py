"""The short bus fuzz (issue 18, item 7): bench/bus_fuzz.py with 2,000 malformed messages against every
service, each on its own session; the long run is ``.venv/bin/python bench/bus_fuzz.py`` (12,000)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location("bus_fuzz", Path(__file__).parents[2] / "bench" / "bus_fuzz.py")
bus_fuzz = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bus_fuzz)


def test_every_malformed_message_is_answered_typed_and_counted_exactly(router_endpoint: str, tmp_path: Path) -> None:
    report = bus_fuzz.run(2000, seed=1, workdir=tmp_path, endpoint=router_endpoint, progress=False)  # its own router
    assert report["failures"] == []
    assert report["reference_identical"]
    assert set(report["outcomes"]) <= {"invalid_request", "bad_request", "published"}
    for svc, c in report["services"].items():
        assert c["rejected"] == c["expected"] > 0, svc
        assert c["errors"] == 0 and c["health_detail_bytes"] < 4000, svc
