"""One service's death is never an outage (issue 18, fault 1): the whole stack as processes under the
launcher's supervision (what ``skylane up`` runs), episodes launched through the gateway's REST API, and
kill -9 of each service in turn mid-episode. Each row of docs/reliability.md's table is checked: what the
running episode did, that the service came back, and that the next episode completes."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest
from fault_helpers import finished, supervised_stack

from skylane.schemas import keys

pytestmark = pytest.mark.slow


def test_kill_9_of_each_service_under_supervision(router_endpoint: str, tmp_path: Path) -> None:
    seen: dict[str, dict] = {}
    with supervised_stack(router_endpoint, tmp_path) as (launcher, api):
        for svc in ("haps-meta", "memory-store", "uav-agent", "channel", "gateway", "sim"):
            ep = f"kill-{svc}"
            api.launch(ep, duration_s=40)
            api.wait(ep, lambda b: b["tick"] >= 40, 60)
            victim = next(c for c in launcher.children if c.service == svc)
            back = threading.Event()
            key = keys.alive(svc, victim.instance)
            launcher.bus.watch_liveliness(key, on_join=lambda _k, e=back: e.set(), history=False)
            t0 = time.monotonic()
            os.kill(victim.proc.pid, signal.SIGKILL)
            body = api.wait(ep, finished, 120)
            seen[svc] = {"state": body["state"], "reason": body["reason"], "after_s": time.monotonic() - t0}
            seen[svc]["degraded_reasons"] = body["metrics"].get("degraded_reasons", [])
            assert back.wait(60), f"{svc} was not restarted"
            api.launch(f"after-{svc}", duration_s=3)
            nxt = api.wait(f"after-{svc}", finished, 120)
            assert nxt["state"] == "completed", (svc, nxt["reason"])
            seen[svc]["next"] = nxt["state"]
            print(svc, seen[svc])
        api.client.close()

    def reasons(svc: str) -> str:
        return "\n".join(seen[svc]["degraded_reasons"])

    # haps-meta: the episode goes on, degraded, Idle in place of the missing directives (counted)
    assert seen["haps-meta"]["state"] == "completed" and "haps-meta did not answer" in reasons("haps-meta")
    # memory-store: goes on, degraded, decisions without memories (counted)
    assert seen["memory-store"]["state"] == "completed" and "memory-store" in reasons("memory-store")
    # uav-agent (the only host): its UAVs hold until the restarted host takes them, degraded
    assert seen["uav-agent"]["state"] == "completed"
    assert "agent host uav-agent-0 lost" in reasons("uav-agent") and "hold-position" in reasons("uav-agent")
    # channel: the episode's radio state is gone with it: ends, naming it
    assert seen["channel"]["state"] == "failed" and seen["channel"]["reason"].startswith("channel lost")
    # gateway: the episode went on; the restarted gateway learns its end from the sim
    assert seen["gateway"]["state"] == "completed"
    # sim: failed "sim lost" within 5 s
    assert seen["sim"]["state"] == "failed" and seen["sim"]["reason"].startswith("sim lost")
    assert seen["sim"]["after_s"] < 5.0
