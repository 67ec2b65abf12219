"""Channel benchmark: one tick of the full network state for M = 30, 300, 3000 UAVs (4 BSs × 3 sectors).

Prints JSON: median and p90 µs per tick of ``ChannelModel.step_arrays`` (links, associations under quotas,
rates, WR, HO) and of ``step`` + ``to_message`` (the service's work per request), plus the growth ratio
against M = 30. Run: ``.venv/bin/python bench/channel.py [--ticks N] [--numpy]``.

``warm_up_s``: the first ``ChannelModel`` of a fresh process, which compiles the channel's kernels
(empty numba cache) or loads them (cached), each in a new interpreter.
``--numpy`` adds the same ticks with the links computed by the numpy implementation the compiled kernel
replaced (``tests/channel/numpy_reference.py``, the kernel's test oracle), side by side in one run.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from skylane.channel.model import ChannelModel
from skylane.schemas.channel_config import ChannelConfig, FullNodePolicy


def _positions(rng: np.random.Generator, m: int) -> np.ndarray:
    return np.column_stack([rng.uniform(0, 1000, m), rng.uniform(0, 1000, m), rng.uniform(100, 300, m)])


def _numpy_links(cfg: ChannelConfig):
    path = Path(__file__).resolve().parents[1] / "tests" / "channel" / "numpy_reference.py"
    spec = importlib.util.spec_from_file_location("numpy_reference", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.NumpyLinkCalculator(cfg).compute


_FIRST_MODEL = (
    "import time; from skylane.channel.model import ChannelModel; from skylane.schemas import ChannelConfig; "
    "t = time.perf_counter(); ChannelModel(ChannelConfig(), 30).step_arrays("
    "__import__('numpy').full((30, 3), 150.0), None, None); print(time.perf_counter() - t)"
)


def warm_up_s() -> dict:
    """Seconds to the first stepped tick of a new process's first model, with an empty and a filled cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        run = [sys.executable, "-c", _FIRST_MODEL]
        out = [float(subprocess.run(run, env=env, check=True, capture_output=True, text=True).stdout) for _ in (0, 1)]
    return {"empty_cache": round(out[0], 3), "cached": round(out[1], 3)}


def bench(m: int, ticks: int, with_message: bool, numpy_links: bool = False) -> dict:
    cfg = ChannelConfig(full_node_policy=FullNodePolicy.outage)  # soft quota at M ≫ 25 would test the overflow loop
    model = ChannelModel(cfg, m, seed=1)
    if numpy_links:
        model.links_calc.compute = _numpy_links(cfg)
    rng = np.random.default_rng(0)
    pos = _positions(rng, m)
    kind = np.zeros(m, dtype=np.int8)
    target = np.full(m, -1)
    model.step_arrays(pos, kind, target)
    times = []
    for k in range(ticks):
        pos = np.clip(pos + rng.normal(0, 0.5, pos.shape), [0, 0, 100], [1000, 1000, 300])
        kind = np.where(rng.random(m) < 0.02, rng.integers(1, 3, m), 0).astype(np.int8)
        target = rng.integers(0, cfg.n_bs, m)
        t0 = time.perf_counter_ns()
        model.step_arrays(pos, kind, target)
        if with_message:
            model.to_message("bench", k)
        times.append(time.perf_counter_ns() - t0)
    us = np.asarray(times) / 1e3
    return {"median_us": round(float(np.median(us)), 1), "p90_us": round(float(np.percentile(us, 90)), 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--numpy", action="store_true", help="also time the numpy links the kernel replaced")
    args = ap.parse_args()
    out: dict = {"bench": "channel", "n_bs": 4, "sectors": 3, "ticks": args.ticks, "step": {}, "step_and_message": {}}
    if args.numpy:
        out |= {"step_numpy_links": {}, "step_and_message_numpy_links": {}}
    for m in (30, 300, 3000):
        n = max(args.ticks * 30 // m, 50)
        out["step"][f"M={m}"] = bench(m, n, with_message=False)
        out["step_and_message"][f"M={m}"] = bench(m, n, with_message=True)
        if args.numpy:
            out["step_numpy_links"][f"M={m}"] = bench(m, n, with_message=False, numpy_links=True)
            out["step_and_message_numpy_links"][f"M={m}"] = bench(m, n, with_message=True, numpy_links=True)
    out["warm_up_s"] = warm_up_s()
    base = out["step"]["M=30"]["median_us"]
    out["growth_vs_M30"] = {k: round(v["median_us"] / base, 2) for k, v in out["step"].items()}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
