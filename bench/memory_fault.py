"""One episode with the memory-store frozen mid-way (SIGSTOP), every deciding tier on its own Zenoh session.

Prints JSON: wall time, the slowest host answer and HAPS decision, ``memory_unavailable``, deadline misses.
``python bench/memory_fault.py [--freeze-s 4] [--old-bus]``. The setup of tests/e2e/test_memory_fault.py:
default scenario, M = 4, 30 s, HAPS every 20 ticks, LLM/HAPS-tick deadline 20 s, a memory-store process
frozen from tick 40. ``--old-bus`` disables ``zenoh.Query.drop`` in this process: the bus as it was before
it dropped each query when its handler returned (docs/reliability.md), to show the stall it caused.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

from skylane.bus import Bus, BusMode, BusSettings, LiveSet
from skylane.cli.episodes import run_over_bus
from skylane.lab.stack import InProcessStack
from skylane.schemas import EpisodeStart, EpisodeStatus, ScenarioConfig, keys, scenarios

DEADLINE_S = 20.0


def scenario() -> ScenarioConfig:
    data = scenarios.load("default").model_dump()
    data.update(n_uavs=4, duration_s=30)
    data["agents"] = {**data["agents"], "memory_fresh": True, "llm_decision_deadline_s": DEADLINE_S}
    data["haps"] = {**data["haps"], "period_ticks": 20, "decision_deadline_s": DEADLINE_S}
    return ScenarioConfig.model_validate(data)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--freeze-s", type=float, default=4.0)
    ap.add_argument("--old-bus", action="store_true")
    args = ap.parse_args()
    if args.old_bus:
        zenoh.Query.drop = lambda self: None
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    tmp = Path(tempfile.mkdtemp(prefix="memory-fault-"))
    router = Bus(BusSettings(mode=BusMode.router, listen=[endpoint], connect=[]), name="router")
    env = {
        **os.environ,
        "SKYLANE_BUS_CONNECT": json.dumps([endpoint]),
        "SKYLANE_INSTANCE": "bench",
        "SKYLANE_LOG_LEVEL": "ERROR",
        "SKYLANE_MEMORY_STORE_DB_PATH": str(tmp / "memory.sqlite"),
    }
    store = subprocess.Popen([sys.executable, "-m", "skylane.memory_store"], env=env)
    buses, stacks = [], []
    try:
        if not LiveSet(router, keys.alive("memory-store", "bench")).start().wait_for(bool, 60):
            raise SystemExit("the memory-store did not come up")
        for services in (("channel",), ("haps-meta",), ("uav-agent",), ("sim",)):
            bus = Bus(BusSettings(mode=BusMode.peer, connect=[endpoint]), name="+".join(services))
            buses.append(bus)
            st = InProcessStack(services=services, bus=bus)
            st.start()
            stacks.append(st)
        frozen: list[float] = []

        def on_status(st: EpisodeStatus, _key: str) -> None:
            if st.tick is not None and st.tick >= 40 and not frozen:
                frozen.append(time.monotonic())
                store.send_signal(signal.SIGSTOP)
                print(f"memory-store frozen at tick {st.tick}", file=sys.stderr)
                threading.Timer(args.freeze_s, lambda: store.send_signal(signal.SIGCONT)).start()

        sim_bus = buses[-1]
        sim_bus.subscribe(keys.status("bench"), EpisodeStatus, on_status)
        t0 = time.monotonic()
        st = run_over_bus(sim_bus, EpisodeStart(episode_id="bench", scenario=scenario(), runs_dir=str(tmp)), False)
        wall = time.monotonic() - t0
        m = st.metrics or {}
        print(
            json.dumps(
                {
                    "old_bus": args.old_bus,
                    "freeze_s": args.freeze_s,
                    "frozen": bool(frozen),
                    "state": st.state.value,
                    "wall_s": round(wall, 2),
                    "host_answer_max_s": m["latency_s"]["agents"]["max"],
                    "haps_decision_max_s": m["latency_s"]["haps"]["max"],
                    "memory_unavailable": m.get("memory_unavailable"),
                    "deadline_misses": m["deadline_misses"],
                    "haps_fallbacks": m["haps_fallbacks"],
                    "decision_outcomes": m["decision_outcomes"],
                }
            )
        )
        time.sleep(args.freeze_s)  # the timer's SIGCONT has fired
    finally:
        store.send_signal(signal.SIGCONT)
        for st_ in reversed(stacks):
            st_.stop()
        for b in buses:
            b.close()
        store.terminate()
        store.wait(10)
        router.close()


if __name__ == "__main__":
    main()
