"""The agents' slow timescale in the closed loop: what an LLM tick of the UAV hosts costs, isolated.

    .venv/bin/python bench/llm_tick.py [--n-uavs 30] [--duration-s 60] [--backend vectorized] [--repeats 3]

Runs the one-process closed loop of ``bench/loop.py`` (deployment (b): every tier in this process, rule
reasoners, the memory-store on SQLite) and times every call of ``DirectiveScheduler.tick`` (the host's
directive step: closing the epochs, T(o) and φ(o), the memory round trip, the policy, applying the answers)
and, inside it, the parts named in ``PARTS`` that the sources on the path have. Each figure is the thread's
CPU time (``time.thread_time``: what a loaded machine's wall clock cannot tell) and its wall time, in ms per
call, over the calls that refreshed every UAV (LLM and HAPS ticks: ``refresh_all``) and the others. Prints
JSON with the episode's metrics digest (``metrics_sha``: equal digests, equal episodes), so two trees can be
compared run for run: run it on clean exports of the two commits alternately, at the same load.
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import importlib
import json
import os
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import loop  # bench/loop.py: the scenario and the one-process run

#: (label, module, attribute path) of the callables timed; those a tree lacks are skipped.
PARTS = (
    ("tick", "skylane.uav_agent.directives", "DirectiveScheduler.tick"),
    ("contexts", "skylane.uav_agent.directives", "DirectiveScheduler._contexts"),
    ("memory_round_trip", "skylane.cognition.advisory", "query_many"),
    ("store_query_batch", "skylane.memory_store.service", "MemoryStoreService._query_batch"),
    ("store_insert_many", "skylane.memory_store.store", "MemoryStore.insert_many"),
    ("store_query_many", "skylane.memory_store.store", "MemoryStore.query_many"),
    ("closed_records", "skylane.uav_agent.epochs", "Epochs.closed_records"),
    ("decide", "skylane.cognition.rule", "RuleUavPolicy.decide"),
    ("apply", "skylane.uav_agent.directives", "DirectiveScheduler._apply"),
    ("book", "skylane.uav_agent.epochs", "Epochs.book"),
)
#: Metrics that are timings (left out of the digest).
TIMING = ("wall_time_s", "setup_s", "real_time_factor", "latency_s", "events", "gc_full_collections", "cpu_s")
TIMING += ("cpu_ms_per_tick",)


class Timers:
    """Per label: (cpu s, wall s) of each call, split by whether the enclosing tick refreshed every UAV."""

    def __init__(self, profile=None) -> None:
        self.profile = profile  # a cProfile.Profile enabled inside the ticks that refresh every UAV, or None
        self.calls: dict[tuple[str, bool], list[tuple[float, float]]] = defaultdict(list)
        self.all_now = False  # inside a tick that refreshes every UAV
        self.depth: dict[str, int] = defaultdict(int)

    def wrap(self, label: str, fn):
        def timed(*args, **kwargs):
            if label == "tick":
                batch = args[2] if len(args) > 2 else kwargs["batch"]
                self.all_now = bool(batch.llm_tick or batch.haps_tick)
            self.depth[label] += 1
            prof = self.profile if label == "tick" and self.all_now else None
            c0, w0 = time.thread_time(), time.perf_counter()
            if prof is not None:
                prof.enable()
            try:
                return fn(*args, **kwargs)
            finally:
                if prof is not None:
                    prof.disable()
                self.depth[label] -= 1
                if not self.depth[label]:  # the outermost call only (recursion, async re-entry)
                    self.calls[(label, self.all_now)].append((time.thread_time() - c0, time.perf_counter() - w0))

        timed.__wrapped__ = fn
        return timed

    def install(self) -> list[str]:
        done = []
        for label, mod_name, path in PARTS:
            try:
                owner = importlib.import_module(mod_name)
            except ImportError:
                continue
            *outer, name = path.split(".")
            for part in outer:
                owner = getattr(owner, part, None)
            if owner is None or not hasattr(owner, name):
                continue
            setattr(owner, name, self.wrap(label, getattr(owner, name)))
            done.append(label)
        return done

    def summary(self, llm_ticks: int) -> dict:
        out: dict[str, dict] = {}
        for (label, every), xs in sorted(self.calls.items()):
            cpu = [c for c, _ in xs]
            wall = [w for _, w in xs]
            out.setdefault(label, {})["refresh_all" if every else "other"] = {
                "calls": len(xs),
                "cpu_ms_mean": round(statistics.fmean(cpu) * 1e3, 4),
                "cpu_ms_median": round(statistics.median(cpu) * 1e3, 4),
                "wall_ms_median": round(statistics.median(wall) * 1e3, 4),
                "cpu_ms_total": round(sum(cpu) * 1e3, 2),
            }
        return out


def digest(metrics: dict) -> str:
    kept = {k: v for k, v in metrics.items() if k not in TIMING}
    return hashlib.sha256(json.dumps(kept, sort_keys=True, default=str).encode()).hexdigest()[:16]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-uavs", type=int, default=30)
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--backend", default="vectorized", choices=["pybullet", "vectorized"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--profile", metavar="FILE", help="cProfile the ticks that refresh every UAV (all repeats) into FILE (pstats)"
    )
    args = ap.parse_args()
    prof = cProfile.Profile() if args.profile else None
    load0 = os.getloadavg()[0]
    sc = loop.scenario(args.n_uavs, args.duration_s, args.backend)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeats):
            timers = Timers(prof)
            installed = timers.install()
            try:
                m = loop.run_inprocess(sc, Path(tmp) / f"r{rep}")
            finally:  # unwrap for the next repeat
                for label, mod_name, path in PARTS:
                    if label not in installed:
                        continue
                    owner = importlib.import_module(mod_name)
                    *outer, name = path.split(".")
                    for part in outer:
                        owner = getattr(owner, part)
                    setattr(owner, name, getattr(owner, name).__wrapped__)
            ticks = max(m.get("ticks", 0), 1)
            tick_all = timers.calls.get(("tick", True), [])
            runs.append(
                {
                    "x_real_time": round(m["real_time_factor"], 2),
                    "cpu_ms_per_tick": round(m["cpu_ms_per_tick"], 3),
                    "ticks": ticks,
                    "metrics_sha": digest(m),
                    # the directive step's CPU time on LLM/HAPS ticks, spread over every tick of the episode
                    "refresh_all_cpu_ms_per_tick": round(sum(c for c, _ in tick_all) / ticks * 1e3, 4),
                    "parts": timers.summary(len(tick_all)),
                }
            )
            print(
                f"run {rep}: {runs[-1]['x_real_time']}x, LLM-tick directive step "
                f"{runs[-1]['parts'].get('tick', {}).get('refresh_all', {}).get('cpu_ms_median')} ms CPU",
                file=sys.stderr,
                flush=True,
            )
    if prof is not None:
        prof.dump_stats(args.profile)
    med = sorted(runs, key=lambda r: r["parts"]["tick"]["refresh_all"]["cpu_ms_median"])[(len(runs) - 1) // 2]
    print(
        json.dumps(
            {
                "bench": "llm_tick",
                "n_uavs": args.n_uavs,
                "duration_s": args.duration_s,
                "backend": args.backend,
                "cpus": os.cpu_count(),
                "load_avg_1m": [load0, os.getloadavg()[0]],
                "identical_metrics": len({r["metrics_sha"] for r in runs}) == 1,
                "tick_refresh_all_cpu_ms_median": [r["parts"]["tick"]["refresh_all"]["cpu_ms_median"] for r in runs],
                "median_run": med,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
