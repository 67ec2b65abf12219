"""Bus benchmark: round trips and throughput between two OS processes over Zenoh on loopback.

    .venv/bin/python bench/bus.py [--n 2000]

Both sides validate every message with its pydantic model, as the services do. Prints JSON:
round-trip latency (median, p99, µs) for one UavObservation and for a 30-UAV ObservationBatch, by
pub/sub ping-pong and by query/reply; 30 separate observations published and all received (the per-tick
fan-out of a 30-UAV episode); one-way throughput (messages/s, congestion control BLOCK); and a request
answered inside the caller's own session by local_dispatch mode (inline / worker / off).

``query_vs_direct_batch30``: the batch's request/reply as a Zenoh query and as the bus's direct put pair
(``BusSettings.direct_replies``, what a Querier uses after its first reply), alternating, with the CPU each
side spends per round trip (getrusage of both processes).

``idle_wakeup`` measures what an idle machine adds to every hop: the query round trip of one observation,
alternately on the quiet machine and with a lowest-priority (nice 19) busy loop keeping the other CPUs
awake, several rounds. On a VM whose idle vCPUs halt (``cpuidle``: the driver and, for haltpoll, how long a
vCPU polls before halting are recorded beside it), each wake-up of a sleeping process costs a trip through
the hypervisor, and a round trip has several. The busy loop is a measurement device, not a
recommendation: it takes CPU from the services.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import subprocess
import sys
import threading
import time

import numpy as np

from skylane.bus import Bus, BusMode, BusSettings, LocalDispatch
from skylane.schemas import EpisodeAck, EpisodeStop, ObservationBatch, UavObservation


def observation(i: int, tick: int = 0) -> UavObservation:
    return UavObservation(
        episode_id="bench",
        tick=tick,
        uav_id=i,
        position_m=(100.0 + i, 200.0, 150.0),
        velocity_mps=(12.0, 0.3, 0.0),
        euler_rad=(0.01, -0.02, 0.5),
        angular_velocity_radps=(0.0, 0.01, 0.0),
        rpm=(7000.0, 7010.0, 6990.0, 7005.0),
        neighbours=[],
        target_m=(900.0, 100.0, 200.0),
        serving_node=-1,
        serving_distance_m=20000.0,
        sinr_db=8.0,
        rate_bps=1.8e7,
        weighted_rate_bps=9e6,
        last_reward=[-0.4, 9.0, 0.0, 0.0],
    )


def child(endpoint: str) -> None:
    with Bus(BusSettings(mode=BusMode.peer, connect=[endpoint])) as bus:
        pong = bus.publisher("bench/pong")
        pong_b = bus.publisher("bench/pong-batch")
        count = {"n": 0}
        bus.subscribe("bench/ping", UavObservation, lambda m, _k: pong.put(m))
        bus.subscribe("bench/ping-batch", ObservationBatch, lambda m, _k: pong_b.put(m))
        bus.queryable("bench/q", UavObservation, lambda m, _k: m)
        bus.queryable("bench/q-batch", ObservationBatch, lambda m, _k: m)

        def flood(_m: UavObservation, _k: str) -> None:
            count["n"] += 1

        bus.subscribe("bench/flood", UavObservation, flood)
        bus.queryable(
            "bench/flood-count",
            EpisodeStop,
            lambda _m, _k: EpisodeAck(episode_id="bench", accepted=True, detail=str(count["n"])),
        )
        bus.queryable(
            "bench/cpu", EpisodeStop, lambda _m, _k: EpisodeAck(episode_id="bench", accepted=True, detail=str(cpu_s()))
        )
        bus.declare_token("bench/child-alive")
        sys.stdin.read()  # the parent closes stdin when done


def cpu_s() -> float:
    """CPU seconds of this process, all its threads (Zenoh's included)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def pct(v: list[float]) -> dict:
    a = np.asarray(v) * 1e6
    return {"median_us": round(float(np.median(a)), 1), "p99_us": round(float(np.percentile(a, 99)), 1), "n": len(a)}


def pingpong(bus: Bus, key_out: str, key_in: str, model, msg, n: int) -> dict:
    ev = threading.Event()
    bus.subscribe(key_in, model, lambda _m, _k: ev.set())
    pub = bus.publisher(key_out)
    time.sleep(0.3)
    samples = []
    for i in range(n + 50):
        ev.clear()
        t = time.perf_counter()
        pub.put(msg)
        if not ev.wait(2.0):
            raise RuntimeError(f"lost a message on {key_out}")
        if i >= 50:  # warm-up
            samples.append(time.perf_counter() - t)
    return pct(samples)


def _round_trips(q, model, msg, n: int) -> list[float]:
    """Seconds per request of ``n`` requests on querier ``q``, after 50 warm-up ones."""
    samples = []
    for i in range(n + 50):
        t = time.perf_counter()
        q.request(msg, model)
        if i >= 50:
            samples.append(time.perf_counter() - t)
    return samples


def queries(bus: Bus, key: str, model, msg, n: int) -> dict:
    return pct(_round_trips(bus.querier(key, 2.0), model, msg, n))


def query_paths(endpoint: str, msg, n: int) -> dict:
    """The 30-UAV batch's request/reply by query (``direct_replies`` off) and by the direct put pair (on, the
    default: a Querier's requests after the first), alternating three times, from a requester session of
    their own: round trip and CPU per round trip of the requester's and the responder's processes."""
    out: dict = {"query": [], "direct": []}
    with Bus(BusSettings(mode=BusMode.peer, connect=[endpoint])) as probe:
        cpu_q = probe.querier("bench/cpu", 2.0)
        child_cpu = lambda: float(cpu_q.request(EpisodeStop(episode_id="bench"), EpisodeAck).detail)  # noqa: E731
        child_cpu()
        for _ in range(3):
            for path in ("query", "direct"):
                with Bus(BusSettings(mode=BusMode.peer, connect=[endpoint], direct_replies=path == "direct")) as b:
                    q = b.querier("bench/q-batch", 2.0)
                    time.sleep(0.3)
                    _round_trips(q, ObservationBatch, msg, 20)  # learns the route (direct)
                    time.sleep(0.2)
                    c0, r0 = child_cpu(), cpu_s()
                    t = _round_trips(q, ObservationBatch, msg, n)
                    c1, r1 = child_cpu(), cpu_s()
                    k = n + 50
                    row = pct(t)
                    row["requester_cpu_us"] = round((r1 - r0) / k * 1e6, 1)  # this process (the router too)
                    row["responder_cpu_us"] = round((c1 - c0) / k * 1e6, 1)
                    out[path].append(row)
    return out


def _cpuidle() -> dict:
    root = "/sys/devices/system/cpu/cpuidle"
    out: dict = {}
    for name in ("current_driver", "current_governor_ro"):
        try:
            with open(f"{root}/{name}") as f:
                out[name] = f.read().strip()
        except OSError:
            pass
    try:
        with open("/sys/module/haltpoll/parameters/guest_halt_poll_ns") as f:
            out["guest_halt_poll_ns"] = int(f.read())
    except (OSError, ValueError):
        pass
    return out


def idle_wakeup(bus: Bus, msg, n: int, rounds: int = 3) -> dict:
    """Query RTT with the machine idle vs with a nice-19 busy loop per other CPU, alternating."""
    q = bus.querier("bench/q", 2.0)

    def rtts() -> list[float]:
        return _round_trips(q, UavObservation, msg, n)

    idle: list[float] = []
    awake: list[float] = []
    spin = "import os\nos.nice(19)\nwhile True: pass"
    for _ in range(rounds):
        idle += rtts()
        loops = [subprocess.Popen([sys.executable, "-c", spin]) for _ in range(max(1, (os.cpu_count() or 2) - 1))]
        try:
            time.sleep(0.2)
            awake += rtts()
        finally:
            for p in loops:
                p.kill()
                p.wait()
    a, b = pct(idle), pct(awake)
    return {
        "idle": a,
        "other_cpus_busy_nice19": b,
        "ratio_median_idle_over_busy": round(a["median_us"] / b["median_us"], 2),
        "cpuidle": _cpuidle(),
    }


def fanout30(bus: Bus, n: int) -> dict:
    """30 separate observations published; time until all 30 echoes are back."""
    got = {"n": 0}
    ev = threading.Event()

    def on(_m, _k):
        got["n"] += 1
        if got["n"] == 30:
            ev.set()

    bus.subscribe("bench/pong", UavObservation, on)
    pub = bus.publisher("bench/ping")
    obs = [observation(i) for i in range(30)]
    time.sleep(0.3)
    samples = []
    for i in range(n // 10 + 20):
        got["n"] = 0
        ev.clear()
        t = time.perf_counter()
        for o in obs:
            pub.put(o)
        if not ev.wait(5.0):
            raise RuntimeError("lost messages in the 30-UAV fan-out")
        if i >= 20:
            samples.append(time.perf_counter() - t)
    return pct(samples)


def throughput(bus: Bus, n: int) -> dict:
    pub = bus.publisher("bench/flood")
    msg = observation(0)
    t = time.perf_counter()
    for _ in range(n):
        pub.put(msg)
    # wait until the child has counted everything (nothing may be lost with BLOCK)
    while True:
        ack = bus.request("bench/flood-count", EpisodeStop(episode_id="bench"), EpisodeAck, 5.0)
        if int(ack.detail) >= n:
            break
        time.sleep(0.01)
    dt = time.perf_counter() - t
    return {"messages": n, "seconds": round(dt, 3), "msgs_per_s": round(n / dt), "received": int(ack.detail)}


def same_session(batch: ObservationBatch, n: int) -> dict:
    """A request whose queryable is on the caller's own session (the in-process stack), by local_dispatch
    mode side by side: inline (the default), worker thread, off (through Zenoh inside the session)."""
    out = {}
    for mode in LocalDispatch:
        with Bus(BusSettings(mode=BusMode.peer, listen=[], connect=[], local_dispatch=mode)) as bus:
            bus.queryable("bench/local", ObservationBatch, lambda m, _k: m)
            out[mode.value] = queries(bus, "bench/local", ObservationBatch, batch, n)
    out["off_over_inline"] = round(out["off"]["median_us"] / out["inline"]["median_us"], 1)
    out["worker_over_inline"] = round(out["worker"]["median_us"] / out["inline"]["median_us"], 1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000, help="round trips per measurement")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child)
        return
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    with Bus(BusSettings(mode=BusMode.router, listen=[endpoint], connect=[])) as bus:
        proc = subprocess.Popen([sys.executable, __file__, "--child", endpoint], stdin=subprocess.PIPE)
        try:
            deadline = time.monotonic() + 20
            while not bus.alive("bench/child-alive"):
                if time.monotonic() > deadline:
                    raise RuntimeError("bench child did not come up")
                time.sleep(0.05)
            one = observation(3)
            batch = ObservationBatch.of([observation(i) for i in range(30)])
            result = {
                "bench": "bus",
                "transport": "zenoh peer↔router, TCP loopback, two processes, pydantic validation on both sides",
                "sizes_bytes": {"observation": len(one.model_dump_json()), "batch30": len(batch.model_dump_json())},
                "pubsub_rtt_observation": pingpong(bus, "bench/ping", "bench/pong", UavObservation, one, args.n),
                "pubsub_rtt_batch30": pingpong(
                    bus, "bench/ping-batch", "bench/pong-batch", ObservationBatch, batch, args.n // 4
                ),
                "query_rtt_observation": queries(bus, "bench/q", UavObservation, one, args.n),
                "query_rtt_batch30": queries(bus, "bench/q-batch", ObservationBatch, batch, args.n // 4),
                "query_vs_direct_batch30": query_paths(endpoint, batch, args.n // 4),
                "fanout30_separate_observations": fanout30(bus, args.n),
                "one_way_throughput_observation": throughput(bus, 20000),
                "same_session_request_batch30": same_session(batch, args.n // 4),
                "idle_wakeup": idle_wakeup(bus, one, args.n // 2),
                "cpus": os.cpu_count(),
            }
        finally:
            proc.stdin.close()
            proc.wait(timeout=10)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
