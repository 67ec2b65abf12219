"""Short diagnostic runs of the tele DDQN's training: what its Q-values and its greedy policy do per episode.

    .venv/bin/python bench/ddqn_diag.py NAME EPISODES DURATION_S '{"value_clip": true}' [--seed S]
        [--method tele-ddqn|ddqn-joint] [--out DIR]

Runs ``skylane.lab.train.train(METHOD, …)`` (the trainer itself: default scenario, M = 10, vectorized
physics, training seed ``--seed`` (0), no held-out episodes; METHOD one of the two Double DQN learners, the
tele DDQN by default) with the given DdqnConfig overrides, and per training episode prints one JSON line:
the trainer's row (total return, handover probability, ε) plus, over that episode, the mean TD loss and
mean Q(s, a) of all gradient steps, the largest action value seen while acting, the share of decisions
whose *greedy* action's tele part is not 'stay' (``greedy_ho``: the policy's own handover rate, without
ε's random actions) and the greedy action shares. A run-away shows as Q rising to several
times its scale (≈ R_tele/(1 − γ)) together with a burst of greedy handovers. Writes DIR/NAME.json.
docs/agents.md ("the tele DDQN") gives the runs that chose the shipped settings.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from skylane.lab import train as T
from skylane.schemas.intents import split_joint_action
from skylane.uav_agent import ddqn as D


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("name")
    ap.add_argument("episodes", type=int)
    ap.add_argument("duration_s", type=float)
    ap.add_argument("overrides", nargs="?", default="{}", help="DdqnConfig fields as JSON")
    ap.add_argument("--seed", type=int, default=0, help="training seed (its scenario seeds and the learner's)")
    ap.add_argument("--method", choices=("tele-ddqn", "ddqn-joint"), default="tele-ddqn")
    ap.add_argument("--out", type=Path, default=Path("runs/ddqn-diag"))
    args = ap.parse_args()
    acc: dict = {}

    def reset() -> None:
        acc.update(loss=[], q=[], qmax=-np.inf, greedy_ho=0, rows=0, acts=None)

    reset()
    update, act = D.DdqnLearner.update, D.DdqnLearner.act

    def traced_update(self):
        m = update(self)
        acc["loss"].append(m["losses/td_loss"])
        acc["q"].append(m["losses/q_values"])
        return m

    def traced_act(self, states, mask=None):
        q = self.q_values(states)
        if mask is not None:
            q = np.where(mask, q, -np.inf)
        g = q.argmax(axis=1)
        acc["greedy_ho"] += int((tele_part(g) != 0).sum())
        acc["rows"] += len(g)
        acc["qmax"] = max(acc["qmax"], float(q.max()))
        counts = np.bincount(g, minlength=q.shape[1])
        acc["acts"] = counts if acc["acts"] is None else acc["acts"] + counts
        return act(self, states, mask)

    D.DdqnLearner.update, D.DdqnLearner.act = traced_update, traced_act
    base = T._load_base("default", None, None)
    n_bs = base.channel.n_bs
    joint = args.method == "ddqn-joint"

    def tele_part(g: np.ndarray) -> np.ndarray:  # the tele action of each greedy choice (0 = stay)
        return np.asarray([split_joint_action(int(a), n_bs)[1] for a in g]) if joint else g

    learner = T.make_learner(args.method, n_bs, args.seed, overrides=json.loads(args.overrides))
    rows: list[dict] = []

    def on_episode(row: dict) -> None:
        n = max(acc["rows"], 1)
        r = {k: row[k] for k in ("episode", "total_return", "handover_probability", "epsilon", "wall_s")}
        r |= {
            "loss_mean": float(np.mean(acc["loss"])) if acc["loss"] else None,
            "q_mean": float(np.mean(acc["q"])) if acc["q"] else None,
            "q_max_acting": acc["qmax"],
            "greedy_ho": acc["greedy_ho"] / n,
            "greedy_action_share": (acc["acts"] / n).round(4).tolist() if acc["acts"] is not None else [],
        }
        rows.append(r)
        print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in r.items()}), flush=True)
        reset()

    t0 = time.monotonic()
    _, res = T.train(
        args.method, base, episodes=args.episodes, seed=args.seed, duration_s=args.duration_s,
        runs_dir=args.out / args.name / "episodes", eval_episodes=0, on_episode=on_episode, learner=learner,
    )  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    summary = {"name": args.name, "method": args.method, "seed": args.seed, "overrides": json.loads(args.overrides)}
    summary["config"] = learner.config
    summary |= {"duration_s": args.duration_s, "wall_s": time.monotonic() - t0, "episodes": rows}
    (args.out / f"{args.name}.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps({"wall_s": summary["wall_s"], "convergence": res.convergence}))


if __name__ == "__main__":
    main()
