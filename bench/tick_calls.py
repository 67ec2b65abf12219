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

from loop import run_inprocess, scenario

from skylane.sim import episode as sim_episode

#: Simulated seconds of the short and the long episode whose difference is counted.
DURATIONS_S = (10.0, 30.0)


def _python_name(frame) -> str:
    return f"{frame.f_globals.get('__name__', '?')}:{frame.f_code.co_qualname}"


def _c_name(fn) -> str:
    mod = getattr(fn, "__module__", None) or type(getattr(fn, "__self__", None)).__module__
    return f"{mod}:{getattr(fn, '__qualname__', repr(fn))}"


def counted_episode(n: int, duration_s: float, backend: str, runs: Path) -> tuple[Counter, Counter, int]:
    """(Python calls, C calls) by function on the episode's thread, and the episode's ticks."""
    py, c = Counter(), Counter()

    def hook(frame, event, arg):
        if event == "call":
            py[_python_name(frame)] += 1
        elif event == "c_call":
            c[_c_name(arg)] += 1

    def install(frame, event, arg):  # each new thread's first profile event: keep counting on the episode's only
        sys.setprofile(hook if threading.current_thread().name.startswith("episode-worker") else None)

    threading.setprofile(install)  # for the threads the stack starts (the sim's episode workers among them)
    try:
        m = run_inprocess(scenario(n, duration_s, backend), runs)
    finally:
        threading.setprofile(None)
    return py, c, int(m.get("ticks", 0))


def _by_module(counts: dict[str, float]) -> Counter:
    out: Counter = Counter()
    for k, v in counts.items():
        out[k.split(":")[0]] += v
    return out


def per_tick(short: tuple[Counter, Counter, int], long: tuple[Counter, Counter, int], top: int) -> dict:
    (p0, c0, t0), (p1, c1, t1) = short, long
    dt = max(t1 - t0, 1)
    py = {k: (p1[k] - p0.get(k, 0)) / dt for k in p1}
    cc = {k: (c1[k] - c0.get(k, 0)) / dt for k in c1}

    def rounded(d, n):
        return {k: round(v, 2) for k, v in sorted(d.items(), key=lambda kv: -kv[1])[:n] if v > 0.01}

    return {
        "ticks": [t0, t1],
        "python_calls_per_tick": round(sum(py.values()), 1),
        "c_calls_per_tick": round(sum(cc.values()), 1),
        "python_by_module": rounded(_by_module(py), top),
        "c_by_module": rounded(_by_module(cc), top),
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
        ticks = max(int(run_inprocess(scenario(n, 60.0, backend), runs).get("ticks", 0)), 1)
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
            runs = [counted_episode(n, s, args.backend, Path(d) / f"calls-{n}-{s:g}") for s in DURATIONS_S]
            out["per_m"][str(n)] = per_tick(runs[0], runs[1], args.top)
            if args.cprofile:
                out["per_m"][str(n)]["cprofile"] = profiled_loop(n, args.backend, Path(d) / f"prof-{n}", args.top)
            print(f"M = {n}: {out['per_m'][str(n)]['python_calls_per_tick']} Python calls a tick", file=sys.stderr)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
