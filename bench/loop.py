"""Closed-loop benchmark: a full lockstep episode, rule backends, two deployments side by side.

    .venv/bin/python bench/loop.py [--n-uavs 30] [--duration-s 30] [--backend pybullet|vectorized|both] [--repeats 3]
    .venv/bin/python bench/loop.py --m-sweep [--duration-s 10] [--repeats 1]

(a) every tier in its own OS process over Zenoh (the launcher's topology), (b) every tier in this process
on one Zenoh session (the in-process stack). Same scenario and seed in both, so the work is identical.
Prints JSON: simulated seconds per wall second (× real time) of the tick loop, the ratio (b)/(a), the CPU
time per tick of (b) (this process over the episode, set-up included: what the wall clock of a loaded shared
machine cannot tell), and the per-tick time split by tier (median per call, and mean ms per tick: channel
step, agents' decisions, HAPS, physics, observation assembly, publishing, and the rest of the loop).
Process start-up and episode set-up (resets, host assignment, model loading) are excluded from × real time
and reported as setup_s.

``--m-sweep``: scaling in one process (the vectorized backend, deployment (b) only) at M = 5, 30, 100, 300,
1000 (``--sweep-m`` to change them), traffic 'corridor' (the default scenario otherwise): ms per tick of
the loop, its split, the full (generation 2) garbage collections during each episode (and how many of
them ran while the tick loop did: the rest are set-up and teardown), and the exponent k
of ms/tick ∝ M^k fitted (least squares on the logs) over the M from 30 up.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

from skylane.cli.episodes import run_over_bus
from skylane.lab.stack import EPISODE_SERVICES, InProcessStack
from skylane.launcher import Launcher
from skylane.schemas import EpisodeStart, ScenarioConfig, scenarios


def scenario(n: int, duration_s: float, backend: str, traffic: str | None = None) -> ScenarioConfig:
    """The embedded default scenario at M = n (its traffic, unless ``traffic`` names another)."""
    data = scenarios.load("default").model_dump()
    data.update(n_uavs=n, duration_s=duration_s, name=f"bench-m{n}")
    data["sim"]["backend"] = backend
    if traffic is not None:
        data["sim"]["traffic"] = traffic
    data["agents"]["memory_fresh"] = True
    return ScenarioConfig.model_validate(data)


#: Tiers measured inside another tier.
NESTED = {"agents_compute"}


def split(metrics: dict, ticks: int) -> dict:
    """Per tier: median and p95 of one call, and its mean cost per tick over the episode (tiers that run on
    some ticks only, like the HAPS, are amortised); ``other`` is the loop's time outside every tier."""
    loop_ms = metrics["sim_time_s"] / metrics["real_time_factor"] * 1e3 / ticks
    out = {}
    for tier, lat in metrics["latency_s"].items():
        if lat["n"]:
            out[tier] = {
                "p50_ms": round(lat["p50"] * 1e3, 3),
                "p95_ms": round(lat["p95"] * 1e3, 3),
                "per_tick_ms": round(lat["total"] / ticks * 1e3, 3),
                "calls": lat["n"],
            }
    # agents_compute is the hosts' own share of agents (the rest is transport): not added twice
    spent = sum(v["per_tick_ms"] for k, v in out.items() if k not in NESTED)
    out["other"] = {"per_tick_ms": round(loop_ms - spent, 3)}
    out["loop"] = {"per_tick_ms": round(loop_ms, 3)}
    return out


def run_processes(sc: ScenarioConfig, runs: Path) -> dict:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {"SKYLANE_MEMORY_STORE_DB_PATH": str(runs / "mem-proc.sqlite"), "SKYLANE_LOG_LEVEL": "WARNING"}
    with Launcher(
        services=EPISODE_SERVICES,
        router_endpoint=f"tcp/127.0.0.1:{port}",
        log_dir=runs / "logs",
        env=env,
        runs_dir=runs,
    ) as lz:
        st = run_over_bus(lz.bus, EpisodeStart(episode_id="bench-proc", scenario=sc, runs_dir=str(runs)), False)
    return st.metrics


def _in_tick_loop() -> bool:
    """Whether some episode worker thread of this process is inside the sim's tick loop right now."""
    for frame in sys._current_frames().values():
        while frame is not None:
            code = frame.f_code
            if code.co_name == "_loop" and code.co_filename.endswith(TICK_LOOP_FILE):
                return True
            frame = frame.f_back
    return False


#: The module whose ``_loop`` is the sim's tick loop.
TICK_LOOP_FILE = str(Path("skylane", "sim", "episode.py"))


def run_inprocess(sc: ScenarioConfig, runs: Path) -> dict:
    over = {"memory-store": {"db_path": str(runs / "mem-inproc.sqlite")}}
    # each full (generation 2) collection while the episode runs in this process: [start, ms, in the tick loop]
    full: list[list] = []

    def on_gc(phase: str, info: dict) -> None:
        if info["generation"] != 2:
            return
        if phase == "start":
            full.append([time.perf_counter(), None, _in_tick_loop()])
        else:
            full[-1][1] = (time.perf_counter() - full[-1][0]) * 1e3

    with InProcessStack(settings_overrides=over) as stack:
        gc.callbacks.append(on_gc)
        cpu0 = time.process_time()
        try:
            st = run_over_bus(
                stack.bus, EpisodeStart(episode_id="bench-inproc", scenario=sc, runs_dir=str(runs)), False
            )
        finally:
            cpu_s = time.process_time() - cpu0
            gc.callbacks.remove(on_gc)
    loop = [ms for _, ms, inside in full if inside]
    gc_full = {
        "n": len(full),
        "total_ms": round(sum(ms for _, ms, _ in full), 1),
        "in_tick_loop": len(loop),
        "in_tick_loop_ms": round(sum(loop), 1),
    }
    # CPU time of this process (every tier's threads) over the episode, set-up included: on a shared machine
    # the wall clock also measures everyone else's load, the CPU time what this deployment costs
    ticks = max(st.metrics.get("ticks", 0), 1)
    return {**st.metrics, "gc_full_collections": gc_full, "cpu_s": cpu_s, "cpu_ms_per_tick": cpu_s / ticks * 1e3}


#: The M of ``--m-sweep``.
SWEEP_M = (5, 30, 100, 300, 1000)
#: Traffic of ``--m-sweep``: 'corridor' (all west → east) has origin slots for 1000 UAVs; the default's
#: 'mixed' lanes hold fewer than 300.
SWEEP_TRAFFIC = "corridor"


def fitted_exponent(ms: list[int], ms_per_tick: list[float]) -> float:
    """k of ms_per_tick ∝ M^k: the least-squares slope of log(ms/tick) on log(M)."""
    x, y = [math.log(m) for m in ms], [math.log(t) for t in ms_per_tick]
    mx, my = sum(x) / len(x), sum(y) / len(y)
    return sum((a - mx) * (b - my) for a, b in zip(x, y, strict=True)) / sum((a - mx) ** 2 for a in x)


def m_sweep(ms: list[int], duration_s: float, repeats: int) -> dict:
    """One process, vectorized backend: the median episode's ms per tick at each M, and the fitted exponent."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for m in ms:
            sc = scenario(m, duration_s, "vectorized", SWEEP_TRAFFIC)
            runs = [run_inprocess(sc, Path(tmp) / f"m{m}-{rep}") for rep in range(repeats)]
            r = median_run(runs)
            tier = split(r, r["ticks"])
            rows.append(
                {
                    "n_uavs": m,
                    "ms_per_tick": tier["loop"]["per_tick_ms"],
                    "ms_per_tick_range": [
                        round(min(split(x, x["ticks"])["loop"]["per_tick_ms"] for x in runs), 3),
                        round(max(split(x, x["ticks"])["loop"]["per_tick_ms"] for x in runs), 3),
                    ],
                    "x_real_time": round(r["real_time_factor"], 2),
                    "cpu_ms_per_tick": round(r["cpu_ms_per_tick"], 3),
                    "ticks": r["ticks"],
                    "gc_full_collections": r["gc_full_collections"],
                    "split_ms_per_tick": {k: v["per_tick_ms"] for k, v in tier.items() if k not in ("loop",)},
                }
            )
            print(f"M = {m}: {rows[-1]['ms_per_tick']} ms/tick", file=sys.stderr, flush=True)
    fit = [r for r in rows if r["n_uavs"] >= 30]
    exponent = fitted_exponent([r["n_uavs"] for r in fit], [r["ms_per_tick"] for r in fit]) if len(fit) > 1 else None
    return {
        "physics": "vectorized",
        "deployment": "one process",
        "traffic": SWEEP_TRAFFIC,
        "duration_s": duration_s,
        "repeats": repeats,
        "rows": rows,
        "exponent_from_30": None if exponent is None else round(exponent, 3),
        "fit_m": [r["n_uavs"] for r in fit],
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-uavs", type=int, default=30)
    ap.add_argument("--duration-s", type=float, default=None, help="simulated seconds (default 30; 10 with --m-sweep)")
    ap.add_argument("--m-sweep", action="store_true", help="scaling in one process, vectorized: ms/tick over M")
    ap.add_argument("--sweep-m", type=int, nargs="+", default=list(SWEEP_M), help="the M of --m-sweep")
    ap.add_argument("--backend", default="both", choices=["pybullet", "vectorized", "both"])
    ap.add_argument(
        "--repeats", type=int, default=1, help="episodes per deployment; the median one is reported, with the range"
    )
    args = ap.parse_args()
    load = os.getloadavg()[0]
    if args.m_sweep:
        out = m_sweep(sorted(args.sweep_m), args.duration_s or 10.0, args.repeats)
        head = {"bench": "loop-m-sweep", "cpus": os.cpu_count(), "load_avg_1m": [load, os.getloadavg()[0]]}
        print(json.dumps({**head, **out}, indent=2))
        return
    args.duration_s = args.duration_s or 30.0
    backends = ["pybullet", "vectorized"] if args.backend == "both" else [args.backend]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for backend in backends:
            sc = scenario(args.n_uavs, args.duration_s, backend)
            runs_a, runs_b = [], []
            for rep in range(args.repeats):
                # (b) first: the processes of (a) leave this process's Zenoh runtime and caches warm with
                # their traffic, which measurably slowed a (b) that ran right after them.
                runs_b.append(run_inprocess(sc, Path(tmp) / f"b-{backend}-{rep}"))
                runs_a.append(run_processes(sc, Path(tmp) / f"a-{backend}-{rep}"))
            a, b = median_run(runs_a), median_run(runs_b)
            timing = ("wall_time_s", "setup_s", "real_time_factor", "latency_s", "events", "gc_full_collections")
            timing += ("cpu_s", "cpu_ms_per_tick")
            same = all(
                {k: v for k, v in r.items() if k not in timing} == {k: v for k, v in a.items() if k not in timing}
                for r in runs_a + runs_b
            )
            results.append(
                {
                    "physics": backend,
                    "n_uavs": args.n_uavs,
                    "sim_time_s": a["sim_time_s"],
                    "repeats": args.repeats,
                    "a_processes_x_real_time": round(a["real_time_factor"], 2),
                    "b_one_process_x_real_time": round(b["real_time_factor"], 2),
                    "b_cpu_ms_per_tick": round(b["cpu_ms_per_tick"], 3),
                    "a_range": [
                        round(min(r["real_time_factor"] for r in runs_a), 2),
                        round(max(r["real_time_factor"] for r in runs_a), 2),
                    ],
                    "b_range": [
                        round(min(r["real_time_factor"] for r in runs_b), 2),
                        round(max(r["real_time_factor"] for r in runs_b), 2),
                    ],
                    "ratio_b_over_a": round(b["real_time_factor"] / a["real_time_factor"], 2),
                    "setup_s": {"a": round(a["setup_s"], 2), "b": round(b["setup_s"], 2)},
                    "identical_metrics": same,  # every run of both deployments: the same metrics
                    "b_gc_full_collections": b["gc_full_collections"],
                    "a_split": split(a, a["ticks"]),
                    "b_split": split(b, b["ticks"]),
                }
            )
    print(
        json.dumps(
            {"bench": "loop", "cpus": os.cpu_count(), "load_avg_1m": [load, os.getloadavg()[0]], "results": results},
            indent=2,
        )
    )


def median_run(runs: list[dict]) -> dict:
    """The run with the median × real time (the lower middle one for an even count)."""
    return sorted(runs, key=lambda r: r["real_time_factor"])[(len(runs) - 1) // 2]


if __name__ == "__main__":
    main()
