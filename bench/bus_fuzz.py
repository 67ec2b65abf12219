"""Bus fuzz (issue 18, item 7): malformed messages on every queryable and subscription of a running stack.

Every service runs in this process on its own Zenoh session (so each keeps its own counters), all on one
router; the fuzzer is another session, so every message crosses the wire like a foreign client's. It sends
``--messages`` requests and publications, each one malformed in one way (random bytes, JSON that is not an
object, unknown fields, a valid body under a non-JSON encoding or another model's schema, a wrong
schema_version, an empty payload, a body for another episode than its key's, a wildcard key, a 1 MB
payload), and checks:

* every request gets an answer: an error reply with a typed code (``invalid_request``, ``bad_request``);
  never none, a timeout, an ``internal`` error or an ok reply;
* every service's ``rejected`` counter grew by exactly the number of messages it refused as invalid
  (requests answered ``invalid_request``, plus each matching subscription of a malformed publication), and
  its ``errors`` counter (handler failures) by nothing;
* no service died (each answers health) and a reference episode's metrics are identical before and after.

``.venv/bin/python bench/bus_fuzz.py`` (default 12,000 messages) prints one JSON object; tests/bus/test_fuzz.py
runs the same with fewer messages.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from skylane.bus import Bus, BusMode, BusSettings
from skylane.cli.episodes import run_over_bus
from skylane.lab.stack import InProcessStack
from skylane.schemas import (
    AgentAssignment,
    ChannelReset,
    ChannelStepRequest,
    EpisodeQuery,
    EpisodeStart,
    EpisodeStatus,
    EpisodeStop,
    HapsDirective,
    HapsMetaObservation,
    HealthQuery,
    HealthReport,
    LlmExchange,
    MemoryInsert,
    MemoryPoolRequest,
    MemoryQuery,
    NetworkState,
    ObservationBatch,
    Reflection,
    ScenarioConfig,
    TickRequest,
    WorldState,
    keys,
    scenarios,
)
from skylane.schemas.memory import MemoryInsertBatch, MemoryQueryBatch

EP = "fuzz-ep"  # the episode id of per-episode keys: no such episode runs
LIVE = "fuzz-live"  # an episode the gateway follows while publications are fuzzed
HOST = "fuzz-host"
#: Metrics of the reference episode that depend on wall time, not on the simulated world.
NON_DETERMINISTIC = {"wall_time_s", "setup_s", "real_time_factor", "latency_s", "events", "code_version"}


def _samples() -> dict[str, object]:
    """One valid message per model where one is easy to build (the malformations that need a valid body)."""
    return {
        "EpisodeStart": EpisodeStart(episode_id=EP, scenario=ScenarioConfig()),
        "EpisodeStop": EpisodeStop(episode_id=EP),
        "EpisodeQuery": EpisodeQuery(episode_id=EP),
        "ChannelReset": ChannelReset(episode_id=EP, tick=0, n_uavs=2, seed=0),
        "TickRequest": TickRequest(episode_id=EP, tick=1),
        "HapsDirective": HapsDirective(episode_id=EP, tick=0, action="idle"),
        "MemoryQuery": MemoryQuery(pool="uav-0", embedding=[0.1, 0.2], k=3),
        "MemoryInsert": MemoryInsert(
            pool="uav-0",
            records=[{"embedding": [0.1, 0.2], "observation": "o", "action": "a", "reward": [0.0, 0.0, 0.0, 0.0]}],
        ),
        "MemoryPoolRequest": MemoryPoolRequest(pool="uav-0"),
        "HealthQuery": HealthQuery(),
        "EpisodeStatus": EpisodeStatus(episode_id=LIVE, state="running"),
    }


def targets(instances: dict[str, str]) -> list[tuple[str, str, str, bool]]:
    """(service, key, model name, episode-scoped) of every queryable of the stack."""
    out = [
        ("sim", keys.ctl("start"), "EpisodeStart", False),
        ("sim", keys.ctl("stop"), "EpisodeStop", False),
        ("sim", keys.ctl("status"), "EpisodeQuery", False),
    ]
    for op, model in (
        ("reset", "ChannelReset"),
        ("step", "ChannelStepRequest"),
        ("meta", "TickRequest"),
        ("apply", "HapsDirective"),
        ("info", "TickRequest"),
        ("end", "EpisodeStop"),
    ):
        out.append(("channel", keys.channel(EP, op), model, True))
    for op, model in (("reset", "EpisodeStart"), ("decide", "HapsMetaObservation"), ("end", "EpisodeStop")):
        out.append(("haps-meta", keys.haps(EP, op), model, True))
    for op, model in (("assign", "AgentAssignment"), ("act", "ObservationBatch"), ("end", "EpisodeStop")):
        out.append(("uav-agent", keys.host(EP, instances["uav-agent"], op), model, True))
    for op, model in (
        ("insert", "MemoryInsert"),
        ("query", "MemoryQuery"),
        ("insert_batch", "MemoryInsertBatch"),
        ("query_batch", "MemoryQueryBatch"),
        ("count", "MemoryPoolRequest"),
        ("clear", "MemoryPoolRequest"),
        ("export", "MemoryPoolRequest"),
    ):
        out.append(("memory-store", keys.memory(op), model, False))
    for svc, inst in instances.items():
        out.append((svc, keys.health(svc, inst), "HealthQuery", False))
    return out


#: Subscriptions the gateway holds for an episode it follows, with how many of its subscribers match the key.
SUBSCRIPTIONS = (
    (keys.status(LIVE), "EpisodeStatus", 2),  # the manager and the recorder
    (keys.world(LIVE), "WorldState", 1),
    (keys.net(LIVE), "NetworkState", 1),
    (keys.events(LIVE, "haps"), "HapsDirective", 1),
    (keys.events(LIVE, "reflection"), "Reflection", 1),
    (keys.events(LIVE, "llm"), "LlmExchange", 1),
)
MODELS = {
    m.__name__: m
    for m in (
        AgentAssignment,
        ChannelReset,
        ChannelStepRequest,
        EpisodeQuery,
        EpisodeStart,
        EpisodeStatus,
        EpisodeStop,
        HapsDirective,
        HapsMetaObservation,
        HealthQuery,
        LlmExchange,
        MemoryInsert,
        MemoryInsertBatch,
        MemoryPoolRequest,
        MemoryQuery,
        MemoryQueryBatch,
        NetworkState,
        ObservationBatch,
        Reflection,
        TickRequest,
        WorldState,
    )
}


def malformed(rng: random.Random, model: str, sample, scoped: bool) -> tuple[str, bytes | None, str, bool]:
    """(kind, payload, encoding, key for another episode) of one malformed message for ``model``."""
    enc = f"application/json;{model}"
    kinds = ["bytes", "not_object", "unknown_fields", "empty", "bad_version_fields"]
    if sample is not None:
        kinds += ["encoding", "other_schema", "bad_version"]
        if scoped:
            kinds.append("other_episode")
    kind = "huge" if rng.random() < 0.01 else rng.choice(kinds)
    if kind == "bytes":
        return kind, bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 64))), enc, False
    if kind == "not_object":
        return kind, rng.choice([b"[]", b"123", b'"x"', b"null", b"true", b"[1, {}]"]), enc, False
    if kind == "unknown_fields":
        body = {f"f{rng.randint(0, 9)}": rng.choice([1, "x", None, [1.5], {"a": 1}]) for _ in range(3)}
        return kind, json.dumps(body).encode(), enc, False
    if kind == "empty":
        return kind, None, enc, False
    if kind == "huge":
        return kind, b"[" + b"1," * (512 * 1024) + b"1]", enc, False
    if kind == "bad_version_fields":  # right shape of nothing, wrong version
        return kind, json.dumps({"schema_version": "9.9", "episode_id": EP, "tick": -1}).encode(), enc, False
    body = json.loads(sample.model_dump_json())
    if kind == "encoding":
        return (
            kind,
            json.dumps(body).encode(),
            rng.choice(["text/plain", "zenoh/bytes", "application/octet-stream"]),
            False,
        )
    if kind == "other_schema":
        other = rng.choice([m for m in MODELS if m != model])
        return kind, json.dumps(body).encode(), f"application/json;{other}", False
    if kind == "bad_version":
        body["schema_version"] = rng.choice(["0.9", "2.0", "", 1])
        return kind, json.dumps(body).encode(), enc, False
    return kind, json.dumps(body).encode(), enc, True  # other_episode: valid body, key of another episode


def _stats(bus: Bus, instances: dict[str, str]) -> dict[str, HealthReport]:
    out = {}
    for svc, inst in instances.items():
        out[svc] = bus.request(keys.health(svc, inst), HealthQuery(), HealthReport, 5.0)
    return out


def _reference(bus: Bus, ep: str) -> dict:
    sc = scenarios.load("default").model_copy(update={"n_uavs": 3, "duration_s": 2.0})
    st = run_over_bus(bus, EpisodeStart(episode_id=ep, scenario=sc), progress=False)
    return {k: v for k, v in st.metrics.items() if k not in NON_DETERMINISTIC} | {"state": st.state.value}


def run(n_messages: int, seed: int, workdir: Path, endpoint: str, progress: bool = True) -> dict:
    rng = random.Random(seed)
    samples = _samples()
    router = Bus(BusSettings(mode=BusMode.router, listen=[endpoint], connect=[]), name="fuzz-router")
    stacks: list[InProcessStack] = []
    buses: list[Bus] = []
    over = {
        "memory-store": {"db_path": workdir / "memory.sqlite3"},
        "sim": {"runs_dir": workdir / "runs", "runs_dir_from_request": False},
        "uav-agent": {"instance": HOST},
        "gateway": {
            "port": 0,
            "runs_dir": workdir / "runs",
            "registry_path": workdir / "registry.sqlite3",
            "rerun_grpc_port": None,
            "rerun_web_port": None,
            "auth_token": "z" * 32,
        },
    }
    instances: dict[str, str] = {}
    client = None
    try:
        for svc in ("memory-store", "channel", "haps-meta", "uav-agent", "sim", "gateway"):
            bus = Bus(BusSettings(mode=BusMode.peer, connect=[endpoint]), name=f"fuzz-{svc}")
            buses.append(bus)
            settings = {"instance": over.get(svc, {}).get("instance", f"{svc}-fuzz"), **over.get(svc, {})}
            st = InProcessStack(services=(svc,), bus=bus, settings_overrides={svc: settings})
            st.start()
            stacks.append(st)
            instances[svc] = settings["instance"]
        client = Bus(BusSettings(mode=BusMode.peer, connect=[endpoint]), name="fuzzer")
        time.sleep(1.0)  # every session has heard of every other
        before = _reference(client, "fuzz-ref-1")
        gw = stacks[-1]["gateway"]
        live_sc = scenarios.load("default").model_copy(update={"n_uavs": 2, "duration_s": 600.0, "mode": "realtime"})
        gw.manager.launch(live_sc, LIVE)  # followed (status + recorder subscriptions) while publications are fuzzed
        base = _stats(client, instances)
        tgt = targets(instances)
        expected_rejected: Counter = Counter()
        outcomes: Counter = Counter()
        failures: list[str] = []
        kinds: Counter = Counter()
        t0 = time.monotonic()
        for i in range(n_messages):
            if rng.random() < 0.15:  # a publication on a followed key
                key, model, subs = rng.choice(SUBSCRIPTIONS)
                kind, payload, enc, _ = malformed(rng, model, samples.get(model), False)
                if kind == "other_episode":
                    continue
                kinds[f"pub:{kind}"] += 1
                client.publish_raw(key, payload or b"", encoding=enc)
                expected_rejected["gateway"] += subs
                outcomes["published"] += 1
                continue
            svc, key, model, scoped = rng.choice(tgt)
            kind, payload, enc, other_ep = malformed(rng, model, samples.get(model), scoped)
            if rng.random() < 0.05 and scoped:  # a wildcard in place of the episode
                key, kind = key.replace(f"/ep/{EP}/", "/ep/*/"), f"{kind}+wildcard"
            if other_ep:
                key = key.replace(f"/ep/{EP}/", "/ep/fuzz-other/")
            kinds[kind] += 1
            replies = client.request_raw(key, payload, enc, timeout_s=5.0)
            verdict = _judge(replies)
            outcomes[verdict] += 1
            if verdict == "invalid_request":
                expected_rejected[svc] += 1
            elif verdict != "bad_request":
                failures.append(f"{svc} {key} {kind}: {verdict} {replies[:1]!r}"[:300])
            if progress and (i + 1) % 1000 == 0:
                print(f"{i + 1}/{n_messages} messages, {time.monotonic() - t0:.1f} s", file=sys.stderr)
        fuzz_s = time.monotonic() - t0
        time.sleep(1.0)  # publications still on their way to the subscribers
        after = _stats(client, instances)
        gw.manager.stop(LIVE)
        counts = {}
        for svc in instances:
            got = after[svc].rejected - base[svc].rejected
            counts[svc] = {
                "rejected": got,
                "expected": expected_rejected[svc],
                "errors": after[svc].errors - base[svc].errors,
                "health_detail_bytes": len(json.dumps(after[svc].detail)),
            }
            if got != expected_rejected[svc]:
                failures.append(f"{svc}: rejected grew by {got}, expected {expected_rejected[svc]}")
            if counts[svc]["errors"]:
                failures.append(f"{svc}: {counts[svc]['errors']} handler errors ({after[svc].last_error})")
        again = _reference(client, "fuzz-ref-2")
        if again != before:
            diff = sorted(k for k in set(before) | set(again) if before.get(k) != again.get(k))
            failures.append(f"reference episode differs after the fuzz: {diff}")
        return {
            "messages": n_messages,
            "seed": seed,
            "fuzz_s": round(fuzz_s, 2),
            "outcomes": dict(outcomes),
            "kinds": dict(sorted(kinds.items())),
            "services": counts,
            "reference_identical": again == before,
            "failures": failures,
        }
    finally:
        if client is not None:
            client.close()
        for st in reversed(stacks):
            st.stop()
        for b in buses:
            b.close()
        router.close()


def _judge(replies: list[tuple[str, bytes, str]]) -> str:
    """The outcome of one malformed request: the error code it got, or what went wrong."""
    if not replies:
        return "no reply"
    if len(replies) > 1:
        return f"{len(replies)} replies"
    kind, payload, _ = replies[0]
    if kind == "ok":
        return "ok reply"
    try:
        err = json.loads(payload)
        code = err["error"]
    except (ValueError, KeyError, TypeError):
        return f"untyped error {payload[:80]!r}"
    return code if code in ("invalid_request", "bad_request") else f"error {code}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=12000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--endpoint", default="tcp/127.0.0.1:7499")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        report = run(args.messages, args.seed, Path(d), args.endpoint)
    print(json.dumps(report, indent=2))
    return 1 if report["failures"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
