"""What one lockstep tick calls: Python functions and C functions (numpy, builtins) per tick, in one process.

    .venv/bin/python bench/tick_calls.py [--n-uavs 5 30] [--backend vectorized] [--top 25] [--cprofile]

A cost model that the wall clock of a shared machine cannot blur: the in-process stack (every tier in this
process, local requests inline, so the channel's, the hosts' and haps-meta's handlers run on the episode's
thread) flies bench/loop.py's scenario twice, for 10 s and for 30 s of simulated time, with a profile hook on
the episode's thread that counts each Python call and each C call by function. The difference of the two
counts divided by the difference of their ticks is the cost of a tick without the episode's set-up and
teardown. Prints JSON per M: Python and C calls per tick, the modules they come from, and the functions
called most often. With the hook on, an episode runs ~10× slower: the counts, not the time, are the result.

``--cprofile``: also one 60 s episode per M with :mod:`cProfile` on the tick loop (the episode thread, from
the loop's first tick to its last), and the functions with the largest own time (``tottime``: a compiled
kernel's time is its caller's, a numba dispatcher being no Python function) in µs per tick. The profiler
inflates every call, so these are shares of the loop, not its speed (bench/loop.py measures that).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import sys
import tempfile
import threading
from collections import Counter
from pathlib import Path

from loop import scenario

from skylane.cli.episodes import run_over_bus
from skylane.lab.stack import InProcessStack
from skylane.schemas import EpisodeStart
from skylane.sim import episode as sim_episode

#: Simulated seconds of the short and the long episode whose difference is counted.
DURATIONS_S = (10.0, 30.0)


def _where(frame, event: str, arg) -> str:
    if event == "call":
        code = frame.f_code
        mod = frame.f_globals.get("__name__", "?")
        return f"{mod}:{code.co_qualname}"
    mod = getattr(arg, "__module__", None) or type(getattr(arg, "__self__", None)).__module__
    return f"{mod}:{getattr(arg, '__qualname__', repr(arg))}"


def counted_episode(n: int, duration_s: float, backend: str, runs: Path) -> tuple[Counter, Counter, int]:
    """(Python calls, C calls) by function on the episode's thread, and the episode's ticks."""
    py, c = Counter(), Counter()

    def hook(frame, event, arg):
        if event == "call":
            py[_where(frame, event, arg)] += 1
        elif event == "c_call":
            c[_where(frame, event, arg)] += 1

    def install(frame, event, arg):  # each new thread's first profile event: keep counting on the episode's only
        sys.setprofile(hook if threading.current_thread().name.startswith("episode-worker") else None)

    sc = scenario(n, duration_s, backend)
    over = {"memory-store": {"db_path": str(runs / f"mem-{n}-{duration_s:g}.sqlite")}}
    threading.setprofile(install)  # for the threads the stack starts (the sim's episode workers among them)
    try:
        with InProcessStack(settings_overrides=over) as stack:
            start = EpisodeStart(episode_id=f"calls-{n}-{duration_s:g}", scenario=sc, runs_dir=str(runs))
            st = run_over_bus(stack.bus, start, False)
    finally:
        threading.setprofile(None)
    return py, c, int(st.metrics.get("ticks", 0))


def per_tick(short: tuple[Counter, Counter, int], long: tuple[Counter, Counter, int], top: int) -> dict:
    (p0, c0, t0), (p1, c1, t1) = short, long
    dt = max(t1 - t0, 1)
    py = {k: (p1[k] - p0.get(k, 0)) / dt for k in p1}
    cc = {k: (c1[k] - c0.get(k, 0)) / dt for k in c1}
    by_module: Counter = Counter()
    for k, v in py.items():
        by_module[k.split(":")[0]] += v
    c_by_module: Counter = Counter()
    for k, v in cc.items():
        c_by_module[k.split(":")[0]] += v

    def rounded(d, n):
        return {k: round(v, 2) for k, v in sorted(d.items(), key=lambda kv: -kv[1])[:n] if v > 0.01}

    return {
        "ticks": [t0, t1],
        "python_calls_per_tick": round(sum(py.values()), 1),
        "c_calls_per_tick": round(sum(cc.values()), 1),
        "python_by_module": rounded(by_module, top),
        "c_by_module": rounded(c_by_module, top),
        "python_functions": rounded(py, top),
        "c_functions": rounded(cc, top),
    }


def profiled_loop(n: int, backend: str, runs: Path, top: int) -> dict:
    """One 60 s episode with cProfile on the tick loop: the functions with the largest own time, µs per tick."""
    prof = cProfile.Profile()
    loop = sim_episode.EpisodeRunner._loop

    def profiled(self):
        prof.enable()
        try:
            return loop(self)
        finally:
            prof.disable()

    sim_episode.EpisodeRunner._loop = profiled
    try:
        sc = scenario(n, 60.0, backend)
        over = {"memory-store": {"db_path": str(runs / f"mem-prof-{n}.sqlite")}}
        with InProcessStack(settings_overrides=over) as stack:
            start = EpisodeStart(episode_id=f"prof-{n}", scenario=sc, runs_dir=str(runs))
            ticks = max(int(run_over_bus(stack.bus, start, False).metrics.get("ticks", 0)), 1)
    finally:
        sim_episode.EpisodeRunner._loop = loop
    stats = pstats.Stats(prof).stats  # {(file, line, name): (cc, nc, tottime, cumtime, callers)}
    total = sum(v[2] for v in stats.values())
    rows = sorted(stats.items(), key=lambda kv: -kv[1][2])[:top]

    def name(key) -> str:
        file, line, fn = key
        return f"{Path(file).name}:{line}({fn})" if file != "~" else fn

    return {
        "ticks": ticks,
        "profiled_us_per_tick": round(total / ticks * 1e6, 1),
        "tottime_us_per_tick": {name(k): round(v[2] / ticks * 1e6, 1) for k, v in rows},
        "calls_per_tick": {name(k): round(v[1] / ticks, 2) for k, v in rows},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-uavs", type=int, nargs="+", default=[5, 30])
    ap.add_argument("--backend", default="vectorized", choices=("vectorized", "pybullet"))
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--cprofile", action="store_true", help="also the own time per function under cProfile")
    args = ap.parse_args()
    out = {"backend": args.backend, "durations_s": DURATIONS_S, "per_m": {}}
    with tempfile.TemporaryDirectory(prefix="skylane-calls-") as d:
        for n in args.n_uavs:
            runs = [counted_episode(n, s, args.backend, Path(d)) for s in DURATIONS_S]
            out["per_m"][str(n)] = per_tick(runs[0], runs[1], args.top)
            if args.cprofile:
                out["per_m"][str(n)]["cprofile"] = profiled_loop(n, args.backend, Path(d), args.top)
            print(f"M = {n}: {out['per_m'][str(n)]['python_calls_per_tick']} Python calls a tick", file=sys.stderr)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
