"""Malformed liveliness tokens and forged health replies (issue 18, fault 5): ignored and counted, never a 500
from GET /health nor a crash of ``skylane status``."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from skylane.bus import Bus, BusMode, BusSettings, LiveSet
from skylane.lab.stack import InProcessStack
from skylane.schemas import HealthQuery, HealthReport, HealthStatus, keys

BAD_KEYS = ("skylane/alive/uav-agent/ghost/extra", "skylane/alive/lonely", "skylane/alive/sim/bad.name")


def _forged_health(_q: HealthQuery, _k: str) -> HealthReport:
    # a reply no real service sends: a service name that cannot be part of a key (built without validation)
    return HealthReport.model_construct(
        schema_version="1.0",
        service="evil/svc",
        instance="x",
        status=HealthStatus.ok,
        version="0",
        uptime_s=0.0,
        pid=1,
        messages_in=0,
        messages_out=0,
        rejected=0,
        errors=0,
        last_error=None,
        detail={},
    )


def test_malformed_tokens_are_ignored_and_counted_by_health_status_and_the_live_set(
    router: Bus, router_endpoint: str, tmp_path: Path
) -> None:
    gw = InProcessStack(
        services=("gateway",),
        bus=router,
        settings_overrides={
            "gateway": {
                "port": 0,
                "runs_dir": tmp_path / "runs",
                "registry_path": tmp_path / "reg.sqlite3",
                "rerun_grpc_port": None,
                "rerun_web_port": None,
                "auth_token": "a" * 32,
            }
        },
    )
    gw.start()
    rogue = Bus(BusSettings(mode=BusMode.peer, connect=[router_endpoint]), name="rogue")
    try:
        for k in BAD_KEYS:
            rogue.declare_token(k)
        rogue.declare_token(keys.alive("uav-agent", "fine-0"))
        rogue.queryable("skylane/health/evil/x", HealthQuery, _forged_health)
        live = LiveSet(router).start()
        assert live.wait_for(lambda ks: keys.alive("uav-agent", "fine-0") in ks, 5.0)
        deadline = time.monotonic() + 5.0
        while live.ignored < len(BAD_KEYS) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert live.snapshot() == [keys.alive("gateway", "gateway-inproc"), keys.alive("uav-agent", "fine-0")]
        assert live.ignored == len(BAD_KEYS) and set(live.ignored_keys) == set(BAD_KEYS)
        assert router.alive(keys.alive_all()) == live.snapshot()

        with urllib.request.urlopen(f"{gw['gateway'].url}/health", timeout=10) as resp:
            assert resp.status == 200
            body = json.loads(resp.read())
        assert {s["key"] for s in body["services"]} == set(live.snapshot())
        assert body["gateway"]["detail"]["ignored_liveliness_keys"] == len(BAD_KEYS)

        cli = Path(sys.executable).with_name("skylane")
        out = subprocess.run(
            [str(cli), "status", "--connect", router_endpoint], capture_output=True, text=True, timeout=60
        )
        assert out.returncode == 0, out.stderr
        assert "fine-0" in out.stdout and "Traceback" not in out.stderr
        assert "ghost" not in out.stdout and "evil" not in out.stdout
    finally:
        rogue.close()
        gw.stop()
