"""Sweep throughput: episodes per hour per method and M with two workers, and the projection for the
paper's full grid (6 densities × 5 methods × 500 episodes of 60 s = 15,000 episodes).

    .venv/bin/python bench/sweep.py [--episodes 1] [--duration-s 60] [--workers 2] [--methods a,b]
                                    [--densities 5,10,15,20,25,30] [--ray]

Runs ``paper-fig9`` (its registered methods unless --methods) through :func:`skylane.lab.sweep.run_sweep`
into a fresh temporary results folder, exactly as ``skylane lab sweep`` does: worker processes start,
the warm-up memory of every density is built, then every episode runs. Prints JSON:

* per (method, M): episodes, mean wall time of an episode in its worker (set-up, memory copy, artifacts and
  record included), of its tick loop, the overhead outside the tick loop, and the episodes per hour that
  ``--workers`` workers sustain on that cell alone;
* the projection: ``fixed_s`` (sweep start → warm-up memory ready: worker start, imports, kernel loading,
  warm-up episodes) + 15,000 × the measured sweep time per episode after it (every cell in the grid's mix,
  parent-side dispatch and fsynced records included). Methods not yet registered (the learned baselines)
  are assumed to cost what the measured methods cost on average; say so when quoting it;
* the same projection from the episodes' CPU time (``projection_from_cpu_time``): on a shared machine the
  wall clock also measures everyone else's load, the CPU time what two free cores would do.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path

from skylane.lab import experiments as xp
from skylane.lab import methods as mth
from skylane.lab.records import read_records
from skylane.lab.sweep import run_sweep
from skylane.runtime.version import code_version

FULL_GRID = 6 * 5 * 500  # densities × methods × episodes of the paper
TARGET_H = 1.5


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=1, help="Episodes per (method, M) cell.")
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--methods", default=None, help="Comma-separated; default: paper-fig9's registered methods.")
    ap.add_argument("--densities", default=None, help="Comma-separated M values; default: paper-fig9's.")
    ap.add_argument("--ray", action="store_true", help="Ray tasks on a local cluster instead of the pool.")
    args = ap.parse_args(argv)

    exp = xp.load("paper-fig9")
    names = args.methods.split(",") if args.methods else [m for m in exp.methods if m in mth.CATALOGUE]
    upd: dict = {"episodes": args.episodes, "duration_s": args.duration_s}
    if args.densities:
        upd["densities"] = [int(x) for x in args.densities.split(",")]
    exp = xp.Experiment.model_validate({**exp.model_dump(), **upd}).select(names)
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        t0 = time.monotonic()
        res = run_sweep(exp, results=Path(tmp) / exp.name, workers=args.workers, ray=args.ray, progress=False)
        wall = time.monotonic() - t0
        recs = [r for r in read_records(Path(tmp) / exp.name) if r.status == "ok"]
    load1 = os.getloadavg()

    cells: dict[tuple[str, int], list] = defaultdict(list)
    for r in recs:
        m = r.metrics
        loop = m["sim_time_s"] / m["real_time_factor"]
        cells[(r.key.method, r.key.n_uavs)].append((r.wall_s, loop, m["setup_s"], r.cpu_s or 0.0))
    per_cell = []
    for (method, n), rows in sorted(cells.items(), key=lambda kv: (exp.methods.index(kv[0][0]), kv[0][1])):
        w = statistics.mean(x[0] for x in rows)
        lp = statistics.mean(x[1] for x in rows)
        per_cell.append(
            {
                "method": method,
                "n_uavs": n,
                "episodes": len(rows),
                "episode_wall_s": round(w, 3),
                "tick_loop_s": round(lp, 3),
                "overhead_s": round(w - lp, 4),
                "setup_s": round(statistics.mean(x[2] for x in rows), 4),
                "cpu_s": round(statistics.mean(x[3] for x in rows), 3),
                "episodes_per_hour": round(args.workers * 3600 / w),
            }
        )
    fixed = res.warmup_wall_s
    per_episode = (wall - fixed) / max(len(recs), 1)
    projected = fixed + FULL_GRID * per_episode
    overheads = [c["overhead_s"] for c in per_cell]
    # On a shared machine the wall clock measures the others' load too; the CPU time the episodes took
    # (worker processes, all threads) says what the two cores would do if they were free.
    cpu_per_episode = statistics.mean(r.cpu_s or 0.0 for r in recs) if recs else 0.0
    projected_cpu = fixed + FULL_GRID * cpu_per_episode / args.workers
    out = {
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "code": code_version().label,
        "cpus": os.cpu_count(),
        "load_avg_before": [round(x, 2) for x in load0],
        "load_avg_after": [round(x, 2) for x in load1],
        "executor": "ray" if args.ray else "pool",
        "workers": args.workers,
        "methods": exp.methods,
        "densities": exp.densities,
        "duration_s": exp.duration_s,
        "episodes": len(recs),
        "failed_attempts": res.failed_attempts,
        "sweep_wall_s": round(wall, 2),
        "fixed_s": round(fixed, 2),
        "per_episode_s": round(per_episode, 3),
        "episodes_per_hour": round(3600 / per_episode),
        "overhead_outside_tick_loop_s": {"mean": round(statistics.mean(overheads), 4), "max": max(overheads)},
        "projection": {
            "episodes": FULL_GRID,
            "hours": round(projected / 3600, 2),
            "target_hours": TARGET_H,
            "meets_target": projected / 3600 <= TARGET_H,
            "assumes": "unregistered methods cost the measured methods' mean per episode",
        },
        "projection_from_cpu_time": {
            "cpu_s_per_episode": round(cpu_per_episode, 3),
            "hours": round(projected_cpu / 3600, 2),
            "meets_target": projected_cpu / 3600 <= TARGET_H,
            "assumes": "fixed_s (wall) + 15,000 × CPU s per episode / workers: the cores free of other work, "
            "workers scaling perfectly",
        },
        "per_cell": per_cell,
    }
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
