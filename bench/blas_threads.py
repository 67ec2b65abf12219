"""Does the DDQN's acting forward pass depend on numpy's BLAS thread count? Prints JSON.

``python bench/blas_threads.py [--rows 5 30 31 32 33 64 100 300 1000]``: the shipped tele DDQN
(``ddqn_default.pt``) evaluates the same random states with OpenBLAS limited to 1 thread and to 2 threads
(threadpoolctl, side by side in one process), per batch size. ``equal_1_vs_2``: bit-identical Q values;
``max_abs_diff``: the largest difference; ``argmax_flips``: rows whose greedy action differs. ``row_alone``:
whether each row's Q values equal those of that row evaluated on its own (a BLAS kernel's summation order
depends on the matrix shape, so a UAV's values can depend on how many UAVs share its batch).

What it means for reproducibility: the services limit BLAS to ``ServiceSettings.blas_threads`` (default 1,
``SKYLANE_BLAS_THREADS``) when they start, so lockstep results are reproducible from (config, seed) under
that setting; a run with another setting is a different run wherever a batch reaches the sizes reported
unequal here.
"""

from __future__ import annotations

import argparse
import json
import platform

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from skylane.uav_agent.ddqn import DdqnPool
from skylane.uav_agent.selection import DEFAULT_CHECKPOINT


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, nargs="+", default=[5, 30, 31, 32, 33, 64, 100, 300, 1000])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    learner = DdqnPool.load(DEFAULT_CHECKPOINT).learner(0)
    rng = np.random.default_rng(args.seed)
    out: dict = {
        "network": [tuple(w.shape) for w, _ in learner._numpy_layers()],
        "blas": [
            {k: i.get(k) for k in ("internal_api", "version", "num_threads", "threading_layer")}
            for i in threadpool_info()
            if i.get("user_api") == "blas"
        ],
        "machine": platform.machine(),
        "by_rows": [],
    }
    for n in args.rows:
        x = rng.random((n, learner.cfg.obs_dim), dtype=np.float32)
        with threadpool_limits(1, "blas"):
            one = learner.q_values(x)
            alone = np.concatenate([learner.q_values(x[i : i + 1]) for i in range(n)])
        with threadpool_limits(2, "blas"):
            two = learner.q_values(x)
        out["by_rows"].append(
            {
                "rows": n,
                "equal_1_vs_2": bool(np.array_equal(one, two)),
                "max_abs_diff": float(np.max(np.abs(one - two))),
                "argmax_flips": int(np.count_nonzero(one.argmax(1) != two.argmax(1))),
                "row_alone": bool(np.array_equal(one, alone)),
            }
        )
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
