"""Cost of the UAV rule reasoner's decide() for one LLM tick: the plain table vs the memory-grounded choice.

Prints JSON. ``python bench/rule_memory.py [--n-uav 30] [--k 5] [--calls 200] [--repeats 5]``. Every UAV
gets K retrieved hits (real records from an InProcessMemory, top-K by φ), all of them cases of its
situation (the worst case: every hit is read and scored); the figure is the best of ``repeats`` means
over ``calls`` calls.
"""

from __future__ import annotations

import argparse
import json
import time

from skylane.cognition.discretize import describe_uav_action, features_text, uav_embedding, uav_features
from skylane.cognition.memory import InProcessMemory
from skylane.cognition.policy import UavContext
from skylane.cognition.rule import RuleUavPolicy
from skylane.schemas import MemoryRecord, Neighbour, UavObservation


def situation(uav: int) -> UavObservation:
    return UavObservation(
        episode_id="bench",
        tick=0,
        uav_id=uav,
        position_m=(100.0, 100.0 + uav, 200.0),
        velocity_mps=(10.0, 0.0, 0.0),
        euler_rad=(0.0, 0.0, 0.0),
        angular_velocity_radps=(0.0, 0.0, 0.0),
        rpm=(9000.0,) * 4,
        target_m=(900.0, 100.0 + uav, 200.0),
        serving_node=0,
        sinr_db=6.0,
        neighbours=[Neighbour(uav_id=99, rel_position_m=(12.0, 0.0, 0.0), rel_velocity_mps=(0.0, 0.0, 0.0))],
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-uav", type=int, default=30)
    ap.add_argument("--k", type=int, default=5)
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    pol = RuleUavPolicy()
    obs = [situation(u) for u in range(args.n_uav)]
    feats = [uav_features(o) for o in obs]
    crashed = describe_uav_action(pol.directive(feats[0]))
    mem = InProcessMemory()
    for u, o in enumerate(obs):
        rec = MemoryRecord(
            embedding=uav_embedding(o).tolist(),
            observation=features_text(feats[u]),
            action=crashed,
            reward=[0.1, 5.0, -100.0, 0.0],
        )
        mem.insert(f"uav-{u}", [rec] * args.k)
    hits = mem.query_many([(f"uav-{u}", uav_embedding(o), args.k) for u, o in enumerate(obs)])
    out: dict[str, float | int] = {"n_uav": args.n_uav, "k": args.k}
    for label, with_hits in (("table_us", False), ("memory_grounded_us", True)):
        ctxs = [
            UavContext(agent_id=f"uav-{u}", tick=0, features=f, memories=hits[u] if with_hits else [])
            for u, f in enumerate(feats)
        ]
        pol.decide(ctxs)  # memos warm
        best = float("inf")
        for _ in range(args.repeats):
            t = time.perf_counter()
            for _ in range(args.calls):
                pol.decide(ctxs)
            best = min(best, (time.perf_counter() - t) / args.calls)
        out[label] = round(best * 1e6, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
