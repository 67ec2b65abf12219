"""A service frozen for 10 s mid-episode (issue 18, "SIGSTOP (10 s) of each service"): the whole stack as
processes under the launcher's supervision (what ``skylane up`` runs), episodes through the gateway's REST
API; the sim, channel, uav-agent and haps-meta each ``SIGSTOP``ped in turn at tick >= 40 and ``SIGCONT``ed 10 s
later. A frozen process is not dead: the launcher leaves it alone, its token goes when its 2 s lease runs out
and comes back when it wakes. Each row of docs/reliability.md's freeze table is checked: what the running
episode did, and that the next episode completes. (gateway and memory-store freezes: test_stuck_episodes.py,
tests/e2e/test_memory_fault.py.)"""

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

#: (service, seconds frozen): 10 s each, and the channel also for less than its 2 s link lease.
CASES = [("haps-meta", 10.0), ("uav-agent", 10.0), ("channel", 1.0), ("channel", 10.0), ("sim", 10.0)]


def test_sigstop_10_s_of_each_service_under_supervision(router_endpoint: str, tmp_path: Path) -> None:
    seen: dict[str, dict] = {}
    with supervised_stack(router_endpoint, tmp_path) as (launcher, api):
        for svc, freeze_s in CASES:
            ep = f"freeze-{svc}-{freeze_s:g}"
            api.launch(ep, duration_s=40)
            api.wait(ep, lambda b: b["tick"] >= 40, 60)
            victim = next(c for c in launcher.children if c.service == svc)
            gone, back = threading.Event(), threading.Event()
            watch = launcher.bus.watch_liveliness(
                keys.alive(svc, victim.instance), on_join=lambda _k, e=back: e.set(),
                on_leave=lambda _k, e=gone: e.set(), history=False,
            )  # fmt: skip
            t0 = time.monotonic()
            os.kill(victim.proc.pid, signal.SIGSTOP)
            final_s = None
            try:
                while time.monotonic() - t0 < freeze_s:  # frozen; when did the episode end, if it did?
                    b = api.get(ep)
                    if final_s is None and b is not None and finished(b):
                        final_s = time.monotonic() - t0
                    time.sleep(0.05)
            finally:
                os.kill(victim.proc.pid, signal.SIGCONT)
                t_wake = time.monotonic()
            # a session the router dropped (the lease ran out) reconnects and declares everything again
            rejoined_s = None
            if gone.is_set():
                assert back.wait(60), f"{svc}: its token did not come back after SIGCONT"
                rejoined_s = round(time.monotonic() - t_wake, 2)
            watch.undeclare()
            body = api.wait(ep, finished, 120)
            case = f"{svc} {freeze_s:g} s"
            seen[case] = {
                "state": body["state"],
                "reason": body["reason"],
                "final_after_stop_s": round(final_s if final_s is not None else time.monotonic() - t0, 2),
                "ended_while_frozen": final_s is not None,
                "degraded_reasons": body["metrics"].get("degraded_reasons", []),
                "token_back_after_wake_s": rejoined_s,
            }
            assert victim.proc.poll() is None and victim in launcher.children, f"{svc}: a frozen service was restarted"
            api.launch(f"after-{ep}", duration_s=3)
            nxt = api.wait(f"after-{ep}", finished, 120)
            seen[case]["next"] = nxt["state"]
            seen[case]["next_degraded"] = nxt["metrics"].get("degraded_reasons", [])
            print(case, seen[case], flush=True)
            assert nxt["state"] == "completed", (case, nxt["reason"])
            assert seen[case]["next_degraded"] == [], (case, seen[case]["next_degraded"])
        api.client.close()

    def reasons(case: str) -> str:
        return "\n".join(seen[case]["degraded_reasons"])

    # haps-meta: the episode goes on, degraded, Idle in place of the directives it missed (counted)
    h = seen["haps-meta 10 s"]
    assert h["state"] == "completed" and "haps-meta did not answer" in reasons("haps-meta 10 s"), h
    # uav-agent (the only host): dropped or lost at its lease, its UAVs hold, degraded; awake, it serves the next
    u = seen["uav-agent 10 s"]
    assert u["state"] == "completed", u
    assert "agent host uav-agent-0 lost" in reasons("uav-agent 10 s") or "unresponsive" in reasons("uav-agent 10 s")
    assert "hold-position fallback" in reasons("uav-agent 10 s")
    # channel: under its 2 s lease a freeze only delays the tick; over it the router drops the frozen session and
    # with it the channel's queryables: the episode ends "channel lost" at the lease, not at the 10 s deadline
    c1, c10 = seen["channel 1 s"], seen["channel 10 s"]
    assert c1["state"] == "completed" and c1["degraded_reasons"] == [], c1
    assert c10["state"] == "failed" and c10["reason"].startswith("channel lost"), c10
    assert c10["ended_while_frozen"] and c10["final_after_stop_s"] < 5.0, c10
    # sim: marked failed "sim lost" by the gateway within 5 s
    m = seen["sim 10 s"]
    assert m["state"] == "failed" and m["reason"].startswith("sim lost"), m
    assert m["ended_while_frozen"] and m["final_after_stop_s"] < 5.0, m
