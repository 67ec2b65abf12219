"""A service limits numpy's BLAS threads when it starts (ServiceSettings.blas_threads)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from skylane.runtime.service import ServiceSettings

# Run in a child: the limit is process-wide and lasting, and other tests should keep the default.
CHILD = """
import json, numpy
from threadpoolctl import threadpool_info
from skylane.bus import Bus, BusMode, BusSettings
from skylane.runtime.service import Service, ServiceSettings
blas = lambda: [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
before = blas()
with Bus(BusSettings(mode=BusMode.peer, listen=["tcp/127.0.0.1:0"], connect=[])) as bus:
    svc = Service(bus, ServiceSettings(blas_threads={n}))
    svc.start()
    print(json.dumps({{"before": before, "after": blas()}}))
    svc.stop()
"""


def _run(n: int) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD.format(n=n)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_started_service_runs_numpy_blas_on_one_thread_by_default() -> None:
    assert ServiceSettings().blas_threads == 1
    got = _run(1)
    assert got["after"] and all(t == 1 for t in got["after"])
    if (os.cpu_count() or 1) > 1 and "OPENBLAS_NUM_THREADS" not in os.environ:
        assert max(got["before"]) > 1  # so the limit is what made it one


def test_zero_leaves_the_library_default() -> None:
    got = _run(0)
    assert got["after"] == got["before"]
