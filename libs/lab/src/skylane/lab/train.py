"""``skylane lab train METHOD``: train a learned policy through real episodes (the sim's episode runner).

METHOD is one of :data:`METHODS`:

* ``tele-ddqn``: the framework's tele DDQN (rule-based flight, the DDQN picks the tele action every tick);
* ``ddqn-joint``: the DDQN baseline over intents × tele actions (:mod:`skylane.uav_agent.joint`);
* ``envelope-morl``: the Envelope MORL baseline on the same space.

Every tier runs in this process on one bus session (the in-process deployment: the same service classes as
``make demo``); the uav-agent host is handed one persistent learner in train mode, so the network, its replay
buffer and ε carry over from episode to episode. Training episode e of training seed S flies scenario seed
:func:`train_seed` (S, e), far from every evaluation seed an experiment uses; after training the greedy
policy (ε = 0) flies held-out seeds (:func:`heldout_seed`). Each run writes ``<out>/checkpoint.pt``,
``<out>/curve.json`` (one row per episode: the per-UAV episode return Σ_k R of each component and their
total, per-tick means, learner state; the budget; convergence) and ``<out>/curve.png``; ``--ship`` also
installs the checkpoint as the method's shipped one (package data) with its record beside it. ``skylane lab
train plot`` draws Fig. 8 (total, transport and telecom reward vs episode, mean and band over seeds) from
several curve files. Outputs go under ``runs/`` by default; nothing is written into ``docs/`` or over a
shipped checkpoint without ``--ship``.
"""

from __future__ import annotations

import json
import logging
import shlex
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import typer

from skylane.runtime.version import code_version
from skylane.schemas import EpisodeStart, ScenarioConfig, scenarios
from skylane.schemas import overrides as ov
from skylane.schemas.intents import CATALOGUE_VERSION, INTENT_NAMES, joint_action_count
from skylane.schemas.joint_config import JointAlgorithm
from skylane.uav_agent.checkpoints import DEFAULT_CHECKPOINTS, LABELS, seed_slot
from skylane.uav_agent.ddqn import DdqnConfig, DdqnPool
from skylane.uav_agent.envelope import REWARD_NAMES, EnvelopeLearner
from skylane.uav_agent.host import DEFAULT_CHECKPOINT
from skylane.uav_agent.joint import (
    DdqnJoint,
    EnvelopeJoint,
    checkpoint_meta,
    envelope_config,
    joint_ddqn_config,
)
from skylane.uav_agent.joint_state import JOINT_STATE_VERSION, joint_state_dim
from skylane.uav_agent.tele_state import n_tele_actions, tele_state_dim

log = logging.getLogger("skylane.lab.train")

app = typer.Typer(help="Train the learned policies (tele-ddqn, ddqn-joint, envelope-morl).", no_args_is_help=True)

METHODS = ("tele-ddqn", "ddqn-joint", "envelope-morl")
#: The shipped checkpoint each method's --ship installs (the one its episodes load as 'default').
SHIPPED = {
    "tele-ddqn": DEFAULT_CHECKPOINT,
    "ddqn-joint": DEFAULT_CHECKPOINTS[JointAlgorithm.ddqn],
    "envelope-morl": DEFAULT_CHECKPOINTS[JointAlgorithm.envelope],
}
#: The methods whose checkpoints have training-seed slots, and their algorithm (the joint methods that ship one).
JOINT_ALGORITHMS = {LABELS[a]: a for a in DEFAULT_CHECKPOINTS}

#: Services an episode needs besides the runner (no memory-store: the agents keep their pools in-process).
SERVICES = ("channel", "haps-meta", "uav-agent")
IN_PROCESS_MEMORY = {"uav-agent": {"memory": "inprocess"}, "haps-meta": {"memory": "inprocess"}}

#: Scenario seeds of training episodes: TRAIN_SEED_BASE + SEED_SPAN·S + e (training seed S, episode e);
#: held-out seeds after training: the same + HELDOUT_OFFSET + i. An experiment's evaluation seeds stay below
#: its warm-up seeds (skylane.lab.experiments: from 1e9, + 10_000·M + i), all below 2e9: no training seed is
#: ever an evaluation seed (tests/lab/test_train.py checks it against the experiments' formulas).
TRAIN_SEED_BASE = 2_000_000_000
SEED_SPAN = 100_000
HELDOUT_OFFSET = 50_000

#: Per-episode metrics copied into each curve row (per UAV-tick means and rates, docs/metrics.md).
METRICS = (
    "transport_reward",
    "telecom_reward",
    "handover_probability",
    "vertical_handover_probability",
    "collision_rate",
    "mission_completion",
    "avg_data_rate_mbps",
    "haps_capacity_violation_pct",
)

#: The training scenario when none is given: the default scenario (M = 10, mixed traffic, rule reasoners)
#: with the vectorized physics (docs/agents.md). Episodes default to 60 s (TRAIN_DURATION_S).
DEFAULT_OVERRIDES = {"sim": {"backend": "vectorized"}}


def train_seed(seed: int, episode: int) -> int:
    if not 0 <= episode < HELDOUT_OFFSET:
        raise ValueError(f"at most {HELDOUT_OFFSET} training episodes per seed")
    return TRAIN_SEED_BASE + SEED_SPAN * seed + episode


def heldout_seed(seed: int, index: int) -> int:
    return TRAIN_SEED_BASE + SEED_SPAN * seed + HELDOUT_OFFSET + index


# --- one learner per method ----------------------------------------------------------------------------
@dataclass
class Learner:
    """What training needs of a method's policy, whatever its algorithm."""

    method: str
    attach: Callable[[Any], None]  # hand the policy to the agent host (persists across episodes)
    detach: Callable[[Any], None]
    set_train: Callable[[bool], None]
    stats: Callable[[], dict]  # env_steps, grad_steps, epsilon, loss
    save: Callable[[Path, dict], Path]
    agents: dict  # scenario overrides under 'agents' that make an episode use this learner
    config: dict
    action_space: str
    n_actions: int
    obs_dim: int


def make_learner(
    method: str, n_bs: int, seed: int, *, objectives: tuple[int, ...] = (0, 3), overrides: dict | None = None
) -> Learner:
    """A fresh learner for ``method``; ``overrides``: config fields of its algorithm (DdqnConfig / EnvelopeConfig)."""
    over = overrides or {}
    if method == "tele-ddqn":
        cfg = DdqnConfig(obs_dim=tele_state_dim(n_bs), n_actions=n_tele_actions(n_bs), seed=seed, **over)
        pool = DdqnPool(cfg, shared=True)

        def attach(host):
            host.ddqn = pool

        def detach(host):
            host.ddqn = None

        return Learner(
            method, attach, detach, pool.set_train, lambda: _ddqn_stats(pool.learner(0)), pool.save,
            {"motion_selector": "directive", "tele_selector": "ddqn", "ddqn_checkpoint": None},
            cfg.to_dict(), "tele", cfg.n_actions, cfg.obs_dim,
        )  # fmt: skip
    if method == "ddqn-joint":
        cfg = joint_ddqn_config(n_bs, seed, **over)
        pol = DdqnJoint(DdqnPool(cfg, shared=True))
        algorithm = JointAlgorithm.ddqn
        stats = lambda: _ddqn_stats(pol.pool.learner(0))  # noqa: E731
        save = lambda path, meta: pol.pool.save(path, meta={**checkpoint_meta(n_bs, algorithm), **meta})  # noqa: E731
        cfg_dict = cfg.to_dict()
    elif method == "envelope-morl":
        ecfg = envelope_config(
            n_bs, seed, **{"objectives": objectives, "eval_preference": _even(len(objectives)), **over}
        )
        pol = EnvelopeJoint(EnvelopeLearner(ecfg), explore_preferences=True)
        algorithm = JointAlgorithm.envelope
        stats = lambda: _envelope_stats(pol.learner)  # noqa: E731
        save = lambda path, meta: pol.learner.save(path, meta={**checkpoint_meta(n_bs, algorithm), **meta})  # noqa: E731
        cfg_dict = ecfg.to_dict()
    else:
        raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")

    def attach_joint(host):
        host.joint = pol

    def detach_joint(host):
        host.joint = None

    return Learner(
        method, attach_joint, detach_joint, pol.set_train, stats, save,
        {"motion_selector": "joint", "joint": {"algorithm": algorithm.value, "checkpoint": None}},
        cfg_dict, "joint", joint_action_count(n_bs), joint_state_dim(n_bs),
    )  # fmt: skip


def _even(k: int) -> tuple[float, ...]:
    return tuple([1.0 / k] * k)


def _ddqn_stats(ln) -> dict:
    return {
        "env_steps": ln.env_steps,
        "grad_steps": ln.grad_steps,
        "epsilon": ln.epsilon,
        "loss": ln.last_metrics.get("losses/td_loss"),
        "q_mean": ln.last_metrics.get("losses/q_values"),  # the scale of Q(s, a): a run-away shows here first
    }


def _envelope_stats(ln) -> dict:
    return {
        "env_steps": ln.env_steps,
        "grad_steps": ln.grad_steps,
        "epsilon": ln.epsilon,
        "loss": ln.last_metrics.get("losses/loss"),
        "homotopy": ln.homotopy,
    }


# --- episodes ------------------------------------------------------------------------------------------
def run_one(stack, sc: ScenarioConfig, episode_id: str, runs_dir: Path) -> dict:
    from skylane.sim.episode import EpisodeRunner

    res = EpisodeRunner(
        stack.bus, EpisodeStart(episode_id=episode_id, scenario=sc, runs_dir=str(runs_dir)), publish_world=False
    ).run()
    if res.state.value != "completed":
        raise RuntimeError(f"episode {episode_id} {res.state.value}: {res.reason}")
    return res.metrics


def episode_row(m: dict) -> dict:
    """Fig. 8's quantities of one episode: the per-UAV episode return Σ_k R of each component (mean over
    UAVs, metrics.json's episode_return_mean) and their total, plus the per-tick metrics of METRICS."""
    ret = [float(x) for x in m["episode_return_mean"]]
    return {
        "total_return": float(sum(ret)),
        "transport_return": ret[0],
        "telecom_return": ret[1],
        "safety_return": ret[2],
        "handover_return": ret[3],
        **{k: m.get(k) for k in METRICS},
    }


def convergence(values: list[float], share: float = 0.1, tol: float = 0.05) -> dict:
    """Converged: the mean of the last ``share`` of the episodes is within ``tol`` (relative) of the mean of
    the ``share`` before it. Needs at least 2/share episodes (20 for 10 %)."""
    n = len(values)
    w = int(n * share)
    if w < 1 or 2 * w > n:
        return {"converged": False, "reason": f"{n} episodes: too few for two windows of {share:.0%}"}
    last, before = float(np.mean(values[n - w :])), float(np.mean(values[n - 2 * w : n - w]))
    rel = abs(last - before) / max(abs(before), 1e-9)
    return {"converged": bool(rel <= tol), "window": w, "last": last, "before": before, "relative_change": rel}


def value_runaway(q_means: list[float | None], share: float = 0.1, ratio: float = 3.0) -> dict:
    """Whether a Q-learner's value scale ran away: the mean Q(s, a) of the last ``share`` of the episodes (each
    episode's last gradient step, the curves' ``q_mean``) above ``ratio`` × its median over the episodes from
    the end of the first window to half-way (after ε's decay, where the values have found their scale). A
    diverged run can look converged by :func:`convergence` (two late windows on a worse plateau: docs/agents.md,
    "The 200-episode runs"). Episodes before the first gradient step have none (skipped); learners without
    ``q_mean`` (Envelope) are not judged (``q_runaway`` None)."""
    first = next((i for i, x in enumerate(q_means) if x is not None), len(q_means))
    q = q_means[first:]
    n = len(q)
    w = int(n * share)
    if None in q or w < 1 or n // 2 <= w:
        return {"q_runaway": None}
    scale, last = float(np.median(q[w : n // 2])), float(np.mean(q[n - w :]))
    return {"q_runaway": bool(last > ratio * scale), "q_scale": scale, "q_last": last, "q_ratio_limit": ratio}


def training_verdict(rows: list[dict]) -> dict:
    """:func:`convergence` of the total returns and :func:`value_runaway` of the Q-values: converged only
    when the returns have settled and the values did not run away."""
    out = {**convergence([r["total_return"] for r in rows]), **value_runaway([r.get("q_mean") for r in rows])}
    if out["q_runaway"]:
        out["converged"] = False
        out["reason"] = (
            f"Q-values ran away: mean q_mean of the last window {out['q_last']:.4g} > "
            f"{out['q_ratio_limit']:g} × {out['q_scale']:.4g} (median after the first window, to half-way)"
        )
    return out


@dataclass
class TrainResult:
    method: str
    seed: int
    episodes: list[dict] = field(default_factory=list)
    evaluation: dict = field(default_factory=dict)
    budget: dict = field(default_factory=dict)
    convergence: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    scenario: dict = field(default_factory=dict)
    checkpoint: str = ""
    command: str = ""
    code_version: str = ""


def training_scenario(
    base: ScenarioConfig, learner: Learner, seed: int, duration_s: float, train: bool
) -> ScenarioConfig:
    agents = {**learner.agents, "ddqn_train": train}
    return ov.apply(ScenarioConfig, base, {"seed": seed, "duration_s": duration_s, "agents": agents})


def train(
    method: str,
    base: ScenarioConfig,
    *,
    episodes: int,
    seed: int,
    duration_s: float,
    runs_dir: Path,
    eval_episodes: int = 2,
    objectives: tuple[int, ...] = (0, 3),
    on_episode: Callable[[dict], None] | None = None,
    learner: Learner | None = None,
    max_wall_s: float | None = None,
) -> tuple[Learner, TrainResult]:
    """Train ``method`` for ``episodes`` episodes of ``duration_s`` on ``base``; evaluate on held-out seeds.
    ``max_wall_s``: stop training (then evaluate and save as usual) once this many wall seconds have passed
    since the start; the budget records the episodes actually flown."""
    from .stack import InProcessStack

    n_bs = base.channel.n_bs
    learner = learner or make_learner(method, n_bs, seed, objectives=objectives)
    out = TrainResult(method=method, seed=seed, config=learner.config)
    t_start = time.monotonic()
    with InProcessStack(services=SERVICES, settings_overrides=IN_PROCESS_MEMORY) as stack:
        host = stack["uav-agent"].host
        learner.attach(host)
        try:
            for e in range(episodes):
                if max_wall_s is not None and time.monotonic() - t_start >= max_wall_s:
                    log.warning("wall budget %.0f s spent after %d of %d episodes", max_wall_s, e, episodes)
                    break
                learner.set_train(True)
                before, t0 = learner.stats(), time.monotonic()
                sc = training_scenario(base, learner, train_seed(seed, e), duration_s, True)
                m = run_one(stack, sc, f"train-{method}-s{seed}-{e:05d}", runs_dir)
                after = learner.stats()
                row = {
                    "episode": e,
                    "seed": sc.seed,
                    **episode_row(m),
                    **after,
                    "transitions": after["env_steps"] - before["env_steps"],
                    "wall_s": time.monotonic() - t0,
                }
                out.episodes.append(row)
                if on_episode:
                    on_episode(row)
            learner.set_train(False)
            rows = []
            for i in range(eval_episodes):
                sc = training_scenario(base, learner, heldout_seed(seed, i), duration_s, False)
                rows.append(episode_row(run_one(stack, sc, f"eval-{method}-s{seed}-{i:03d}", runs_dir)))
            if rows:
                out.evaluation = {
                    "seeds": [heldout_seed(seed, i) for i in range(eval_episodes)],
                    **{k: float(np.mean([r[k] for r in rows])) for k in rows[0] if rows[0][k] is not None},
                }
        finally:
            learner.detach(host)
    wall = time.monotonic() - t_start
    last = learner.stats()
    flown = len(out.episodes)
    out.budget = {
        "episodes": flown,
        "episodes_requested": episodes,
        "max_wall_s": max_wall_s,
        "duration_s": duration_s,
        "n_uavs": base.n_uavs,
        "simulated_s": flown * duration_s,
        "simulated_uav_s": flown * duration_s * base.n_uavs,
        "transitions": last["env_steps"],
        "grad_steps": last["grad_steps"],
        "wall_s": wall,
        "physics": base.sim.backend.value,
        "training_seeds": [train_seed(seed, 0), train_seed(seed, flown - 1)] if flown else [],
        "heldout_seeds": out.evaluation.get("seeds", []),
    }
    out.convergence = training_verdict(out.episodes)
    if out.convergence.get("q_runaway"):
        log.warning("%s seed %d: %s", method, seed, out.convergence["reason"])
    out.scenario = {"name": base.name, "n_uavs": base.n_uavs, "n_bs": n_bs, "traffic": base.sim.traffic.value}
    return learner, out


# --- plots ---------------------------------------------------------------------------------------------
PANELS = (
    ("total_return", "total reward Σ R"),
    ("transport_return", "transport Σ R_tran"),
    ("telecom_return", "telecom Σ R_tele"),
)


def _smoothed(y: list[float], smooth: int) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    return np.convolve(y, np.ones(smooth) / smooth, mode="valid") if smooth > 1 else y


def method_label(method: str, lengths: list[int], duration_s: float) -> str:
    """The legend entry of one method: its episode length and seeds, and where their runs differ in length,
    that the mean and band cover only the shortest (the longest run continues as a dashed line)."""
    k = len(lengths)
    if k == 1 or len(set(lengths)) == 1:
        return f"{method}: {duration_s:g} s episodes, {k} seed{'s' if k > 1 else ''} × {lengths[0]} episodes"
    runs = "/".join(str(n) for n in lengths)
    return (
        f"{method}: {duration_s:g} s episodes, {k} seeds of {runs} episodes (wall budget): "
        f"mean and band over the first {min(lengths)}, dashed = the longest seed alone"
    )


def plot_curves(curves: list[dict], path: Path, smooth: int = 1) -> Path:
    """Fig. 8: one line per method (mean over its curve files' seeds) with a min–max band, three panels.
    Where a method's seeds ran different numbers of episodes (a wall budget stopped some), the mean and band
    stop at the shortest run, the longest run goes on as a dashed line, and the legend says so."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_method: dict[str, list[dict]] = {}
    for c in curves:
        by_method.setdefault(c["method"], []).append(c)
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6 + 0.3 * len(by_method)))
    for (key, title), ax in zip(PANELS, axes, strict=True):
        for i, (method, cs) in enumerate(sorted(by_method.items())):
            cs = sorted(cs, key=lambda c: c["seed"])
            lengths = [len(c["episodes"]) for c in cs]
            n = min(lengths)
            ys = np.array([_smoothed([r[key] for r in c["episodes"][:n]], smooth) for c in cs])
            x = np.arange(ys.shape[1]) + (smooth - 1)
            label = method_label(method, lengths, cs[0]["budget"]["duration_s"])
            ax.plot(x, ys.mean(axis=0), color=f"C{i}", label=label)
            if len(cs) > 1:
                ax.fill_between(x, ys.min(axis=0), ys.max(axis=0), color=f"C{i}", alpha=0.2, lw=0)
            if max(lengths) > n:
                longest = cs[int(np.argmax(lengths))]
                y = _smoothed([r[key] for r in longest["episodes"]], smooth)
                xl = np.arange(len(y)) + (smooth - 1)
                ax.plot(xl[len(x) - 1 :], y[len(x) - 1 :], color=f"C{i}", ls="--", lw=1)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("training episode")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("per-UAV episode return")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=1, fontsize=8, frameon=False)
    d = curves[0]["budget"]
    fig.suptitle(
        f"skylane lab train — M = {d['n_uavs']}, {d['physics']} physics; line: mean over seeds, band: min–max"
        + (f", moving average of {smooth}" if smooth > 1 else ""),
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.06 * len(by_method), 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --- CLI -----------------------------------------------------------------------------------------------
def _load_base(scenario: str, n_uavs: int | None, physics: str | None) -> ScenarioConfig:
    p = Path(scenario)
    base = ScenarioConfig.from_yaml(p) if p.suffix in (".yaml", ".yml") else scenarios.load(scenario)
    over: dict = {"sim": {"backend": physics or DEFAULT_OVERRIDES["sim"]["backend"]}}
    if n_uavs is not None:
        over["n_uavs"] = n_uavs
    return ov.apply(ScenarioConfig, base, over)


def _check_out(out: Path) -> None:
    """The shipped checkpoints' folder is written only by --ship (with each checkpoint's record)."""
    res, data = out.resolve(), DEFAULT_CHECKPOINT.parent.resolve()
    if res == data or data in res.parents:
        raise typer.BadParameter(f"{out} is the shipped checkpoints' folder: use --ship", param_hint="--out")


def _write_json(path: Path, data: dict | list, compact_form: bool = False) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    text = json.dumps(data, separators=(",", ":")) if compact_form else json.dumps(data, indent=2)
    tmp.write_text(text + "\n")
    tmp.replace(path)


def record(result: TrainResult, learner: Learner, n_bs: int) -> dict:
    """What is stored next to a checkpoint: how it was made and for which space."""
    return {
        "method": result.method,
        "command": result.command,
        "code_version": result.code_version,
        "trained_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "budget": result.budget,
        "network_seed": result.seed,
        "converged": result.convergence.get("converged", False),
        "convergence": result.convergence,
        "evaluation": result.evaluation,
        "scenario": result.scenario,
        "n_bs": n_bs,
        "action_space": learner.action_space,
        "n_actions": learner.n_actions,
        "obs_dim": learner.obs_dim,
        "intents": list(INTENT_NAMES) if learner.action_space == "joint" else None,
        "catalogue_version": CATALOGUE_VERSION if learner.action_space == "joint" else None,
        "state_version": JOINT_STATE_VERSION if learner.action_space == "joint" else None,
        "reward_names": list(REWARD_NAMES),
        "config": result.config,
    }


def _train_cmd(
    method: str,
    episodes: int,
    seed: int,
    duration_s: float,
    out: Path | None,
    scenario: str,
    n_uavs: int | None,
    physics: str | None,
    eval_episodes: int,
    ship: bool,
    objectives: str = "0,3",
    max_wall_s: float | None = None,
) -> None:
    from rich.console import Console

    console = Console(stderr=True, soft_wrap=True)
    out = out or Path("runs") / "train" / f"{method}-seed{seed}"
    _check_out(out)
    base = _load_base(scenario, n_uavs, physics)
    objs = tuple(int(x) for x in objectives.split(","))
    t0 = time.monotonic()
    curve_path = out / "curve.json"
    partial = TrainResult(method=method, seed=seed)

    def on_episode(row: dict) -> None:
        partial.episodes.append(row)
        _write_json(curve_path, {**partial.__dict__, "partial": True})  # a killed run leaves its curve
        loss = "-" if row["loss"] is None else f"{row['loss']:.4g}"
        console.print(
            f"[{method} s{seed}] episode {row['episode'] + 1}/{episodes}  total {row['total_return']:.1f}  "
            f"tran {row['transport_return']:.2f}  tele {row['telecom_return']:.1f}  "
            f"HO {row['handover_probability']:.4f}  ε {row['epsilon']:.2f}  loss {loss}  {row['wall_s']:.1f} s  "
            f"(elapsed {time.monotonic() - t0:.0f} s)",
            highlight=False,
        )

    learner, result = train(
        method,
        base,
        episodes=episodes,
        seed=seed,
        duration_s=duration_s,
        runs_dir=out / "episodes",
        eval_episodes=eval_episodes,
        objectives=objs,
        on_episode=on_episode,
        max_wall_s=max_wall_s,
    )
    args = [method, "--episodes", episodes, "--seed", seed, "--duration-s", duration_s, "--scenario", scenario]
    args += ["--physics", base.sim.backend.value, "--eval-episodes", eval_episodes]
    if n_uavs is not None:
        args += ["--n-uavs", n_uavs]
    if method == "envelope-morl":
        args += ["--objectives", objectives]
    if max_wall_s is not None:
        args += ["--max-wall-s", max_wall_s]
    result.command = "skylane lab train " + " ".join(shlex.quote(str(a)) for a in args)
    result.code_version = code_version().label
    meta = record(result, learner, base.channel.n_bs)
    result.checkpoint = str(learner.save(out / "checkpoint.pt", {"record": meta}))
    _write_json(curve_path, result.__dict__)
    plot_curves([result.__dict__], out / "curve.png")
    console.print(f"checkpoint {result.checkpoint}; curve {curve_path} and {out / 'curve.png'}")
    console.print(f"convergence: {result.convergence}")
    if ship:
        dest = install(method, Path(result.checkpoint), meta, curve_path)
        console.print(f"shipped as {dest} (record {dest.with_suffix('.json')})")
    print(json.dumps({"checkpoint": result.checkpoint, "budget": result.budget, "convergence": result.convergence}))


def shipped_path(method: str, training_seed: int | None = None) -> Path:
    """Where ``method``'s shipped checkpoint lives: the default one (what its episodes load as 'default'), or
    with ``training_seed`` the slot of that training seed (seed 0 is the default; joint methods only: their
    episodes name the slot as ``agents.joint.checkpoint: seed<S>``, the sweep's method ``<method>-s<S>``)."""
    if not training_seed:
        return SHIPPED[method]
    if method not in JOINT_ALGORITHMS:
        slots = ", ".join(JOINT_ALGORITHMS)
        raise ValueError(f"{method} ships one checkpoint only (training-seed slots are for {slots})")
    return seed_slot(SHIPPED[method], training_seed)


def install(method: str, checkpoint: Path, meta: dict, curve_path: Path, training_seed: int | None = None) -> Path:
    """Install ``checkpoint`` as ``method``'s shipped one (package data), or in the slot of ``training_seed``
    (:func:`shipped_path`), with its record ``meta`` beside it."""
    dest = shipped_path(method, training_seed)
    shutil.copyfile(checkpoint, dest)
    _write_json(dest.with_suffix(".json"), {**meta, "checkpoint": dest.name, "curve": str(curve_path)})
    return dest


_EPISODES = typer.Option(200, min=1, help="Training episodes.")
_SEED = typer.Option(0, min=0, help="Training seed: the network, ε draws, replay sampling and the episodes' seeds.")
#: Flight time of a training episode by default, s: the evaluation experiments' episode length. The default
#: scenario's missions are 460–750 m long (35–55 s at the decoder's 14 m/s), so on the 20 s episodes used
#: before no mission could ever be completed in training and a learner never saw an arrival.
TRAIN_DURATION_S = 60.0
_DURATION = typer.Option(TRAIN_DURATION_S, help="Flight time per training episode, s.")
_OUT = typer.Option(None, help="Output folder (default runs/train/<method>-seed<S>).")
_SCENARIO = typer.Option("default", help="Shipped scenario name or YAML file to train on.")
_N_UAVS = typer.Option(None, help="M (default: the scenario's).")
_PHYSICS = typer.Option(None, help="Physics backend (default vectorized).")
_EVAL = typer.Option(2, min=0, help="Held-out episodes flown by the greedy policy after training.")
_SHIP = typer.Option(False, help="Also install the checkpoint as the method's shipped one (package data).")
_MAX_WALL = typer.Option(
    None, min=1.0, help="Wall-time budget, s: stop training after it (then evaluate and save); default none."
)


@app.command("tele-ddqn")
def tele_ddqn_cmd(
    episodes: int = _EPISODES, seed: int = _SEED, duration_s: float = _DURATION, out: Path | None = _OUT,
    scenario: str = _SCENARIO, n_uavs: int | None = _N_UAVS, physics: str | None = _PHYSICS,
    eval_episodes: int = _EVAL, ship: bool = _SHIP, max_wall_s: float | None = _MAX_WALL,
) -> None:  # fmt: skip
    """The framework's tele DDQN (rule-based flight; the DDQN picks the tele action every tick)."""
    _train_cmd(
        "tele-ddqn", episodes, seed, duration_s, out, scenario, n_uavs, physics, eval_episodes, ship,
        max_wall_s=max_wall_s,
    )  # fmt: skip


@app.command("ddqn-joint")
def ddqn_joint_cmd(
    episodes: int = _EPISODES, seed: int = _SEED, duration_s: float = _DURATION, out: Path | None = _OUT,
    scenario: str = _SCENARIO, n_uavs: int | None = _N_UAVS, physics: str | None = _PHYSICS,
    eval_episodes: int = _EVAL, ship: bool = _SHIP, max_wall_s: float | None = _MAX_WALL,
) -> None:  # fmt: skip
    """The DDQN baseline: one shared Double DQN over intents × tele actions, reward w·R (JOINT_REWARD_WEIGHTS)."""
    _train_cmd(
        "ddqn-joint", episodes, seed, duration_s, out, scenario, n_uavs, physics, eval_episodes, ship,
        max_wall_s=max_wall_s,
    )  # fmt: skip


@app.command("envelope-morl")
def envelope_cmd(
    episodes: int = _EPISODES, seed: int = _SEED, duration_s: float = _DURATION, out: Path | None = _OUT,
    scenario: str = _SCENARIO, n_uavs: int | None = _N_UAVS, physics: str | None = _PHYSICS,
    eval_episodes: int = _EVAL, ship: bool = _SHIP,
    objectives: str = typer.Option("0,3", help="Reward components as objectives (0 R_tran, 1 R_tele, 2 −C_safe, "
                                   "3 −C_HO); evaluated at equal weights."),
    max_wall_s: float | None = _MAX_WALL,
) -> None:  # fmt: skip
    """The Envelope MORL baseline on intents × tele actions (objectives [R_tran, −C_HO] by default)."""
    _train_cmd(
        "envelope-morl", episodes, seed, duration_s, out, scenario, n_uavs, physics, eval_episodes, ship, objectives,
        max_wall_s,
    )  # fmt: skip


class Slot(str, Enum):
    default = "default"  # the method's shipped checkpoint (what its episodes load as 'default')
    seed = "seed"  # the slot of the run's training seed (seed 0: the default)


@app.command("ship")
def ship_cmd(
    run: Path = typer.Argument(..., help="Output folder of a finished 'skylane lab train' run."),
    slot: Slot = typer.Option(
        Slot.default,
        help="default: as the method's shipped checkpoint; seed: in the slot of the run's training seed "
        "(joint methods; flown as agents.joint.checkpoint seed<S>, the sweep's method <method>-s<S>).",
    ),
) -> None:
    """Install a finished run's checkpoint as its method's shipped one, with the record the run stored in it
    (what --ship does at the end of a run, for a run that was judged first)."""
    import torch

    curve_path = run / "curve.json"
    curve = json.loads(curve_path.read_text())
    if curve.get("partial"):
        raise typer.BadParameter(f"{run} did not finish (its curve is partial)", param_hint="RUN")
    blob = torch.load(run / "checkpoint.pt", weights_only=True, map_location="cpu")
    meta = (blob.get("meta") or {}).get("record")
    if not meta or meta.get("method") != curve["method"]:
        raise typer.BadParameter(f"{run}/checkpoint.pt holds no training record of {curve['method']}", param_hint="RUN")
    seed = int(meta["network_seed"]) if slot is Slot.seed else None
    try:
        dest = install(curve["method"], run / "checkpoint.pt", meta, curve_path, seed)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--slot") from None
    print(json.dumps({"shipped": str(dest), "record": str(dest.with_suffix(".json")), "method": curve["method"]}))


def evaluate_checkpoint(
    method: str, checkpoint: Path, base: ScenarioConfig, *, episodes: int, seed: int, duration_s: float, runs_dir: Path
) -> dict:
    """The greedy policy of ``checkpoint`` (ε = 0, no learning) on the held-out seeds ``heldout_seed(seed, i)``,
    i < episodes: the means of :func:`episode_row` over them. Its own in-process stack, so the memory the
    rule reasoner accumulates over the episodes is the same for every checkpoint evaluated this way."""
    from .stack import InProcessStack

    if method == "tele-ddqn":
        agents = {"motion_selector": "directive", "tele_selector": "ddqn", "ddqn_checkpoint": str(checkpoint)}
    else:
        algorithm = JOINT_ALGORITHMS[method]
        agents = {"motion_selector": "joint", "joint": {"algorithm": algorithm.value, "checkpoint": str(checkpoint)}}
    rows = []
    with InProcessStack(services=SERVICES, settings_overrides=IN_PROCESS_MEMORY) as stack:
        for i in range(episodes):
            over = {"seed": heldout_seed(seed, i), "duration_s": duration_s, "agents": {**agents, "ddqn_train": False}}
            sc = ov.apply(ScenarioConfig, base, over)
            episode_id = f"heldout-{method}-{checkpoint.parent.name}-{checkpoint.stem}-s{seed}-{i:03d}"
            rows.append({"seed": sc.seed, **episode_row(run_one(stack, sc, episode_id, runs_dir))})
    return {
        "checkpoint": str(checkpoint),
        "seeds": [heldout_seed(seed, i) for i in range(episodes)],
        "duration_s": duration_s,
        **{k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "seed" and rows[0][k] is not None},
        "episodes": rows,
    }


def objective_weights(checkpoint: Path) -> tuple[float, ...]:
    """The weights over [R_tran, R_tele, −C_safe, −C_HO] of what the checkpoint's learner maximised: a DDQN's
    ``reward_weights``; an Envelope learner's ``eval_preference`` on its ``objectives`` (0 elsewhere)."""
    import torch

    cfg = torch.load(checkpoint, weights_only=True, map_location="cpu")["config"]
    if "objectives" in cfg:
        w = [0.0] * len(REWARD_NAMES)
        for i, p in zip(cfg["objectives"], cfg["eval_preference"], strict=True):
            w[int(i)] = float(p)
        return tuple(w)
    return tuple(float(x) for x in cfg["reward_weights"])


#: Per-episode returns in the order of the weights of :func:`objective_weights`.
RETURNS = ("transport_return", "telecom_return", "safety_return", "handover_return")


def paired_comparison(base: dict, other: dict, weights: tuple[float, ...]) -> dict:
    """``other − base`` over the held-out episodes both flew (the same seeds, paired): the learner's objective
    w · (per-UAV episode returns) with its mean difference, 95 % bootstrap CI and the episodes ``other`` won,
    and the mean difference with CI of every per-tick metric. What decides whether ``other`` replaces ``base``."""
    from .stats import paired_difference

    if base["seeds"] != other["seeds"]:
        raise ValueError(f"{other['checkpoint']} flew other seeds than {base['checkpoint']}: not paired")

    def objective(r: dict) -> list[float]:
        return [float(np.dot(weights, [e[k] for k in RETURNS])) for e in r["episodes"]]

    a, b = objective(other), objective(base)
    out = {
        "base": base["checkpoint"],
        "checkpoint": other["checkpoint"],
        "weights": list(weights),
        "objective": paired_difference(a, b)[0].model_dump(),
        "wins": int(sum(x > y for x, y in zip(a, b, strict=True))),
        "episodes": len(a),
    }
    for k in (*RETURNS, *METRICS):
        xa, xb = [e.get(k) for e in other["episodes"]], [e.get(k) for e in base["episodes"]]
        if None not in xa and None not in xb:
            out[k] = paired_difference(xa, xb)[0].model_dump()
    return out


@app.command("evaluate")
def evaluate_cmd(
    method: str = typer.Argument(..., help=f"One of {', '.join(METHODS)}."),
    checkpoints: list[Path] = typer.Argument(..., help="Checkpoint files to fly (each its own held-out run)."),
    episodes: int = typer.Option(5, min=1, help="Held-out episodes per checkpoint."),
    seed: int = typer.Option(0, min=0, help="Training seed whose held-out seeds are flown (never training seeds)."),
    duration_s: float = _DURATION,
    scenario: str = _SCENARIO,
    physics: str | None = _PHYSICS,
    out: Path | None = typer.Option(None, help="Also write the results here (JSON)."),
) -> None:
    """Held-out evaluation: each checkpoint's greedy policy on the same held-out seeds, and each after the first
    against the first, paired by seed, on its learner's objective (what decides whether a new checkpoint
    replaces a shipped one: give the shipped one first)."""
    if method not in METHODS:
        raise typer.BadParameter(f"unknown method {method!r}; known: {', '.join(METHODS)}", param_hint="METHOD")
    base = _load_base(scenario, None, physics)
    runs_dir = Path("runs") / "train" / "heldout"
    for c in checkpoints:  # all checked before the first is flown
        if not c.is_file():
            raise typer.BadParameter(f"{c}: no such checkpoint file", param_hint="CHECKPOINTS")
    res = []
    for c in checkpoints:
        r = evaluate_checkpoint(method, c, base, episodes=episodes, seed=seed, duration_s=duration_s, runs_dir=runs_dir)
        res.append(r)
        print(json.dumps(r), flush=True)
    paired = [paired_comparison(res[0], r, objective_weights(Path(r["checkpoint"]))) for r in res[1:]]
    for p in paired:
        o = p["objective"]
        print(
            f"{p['checkpoint']} − {p['base']}: objective w·R per UAV-episode {o['mean']:+.2f} "
            f"[{o['lo']:+.2f}, {o['hi']:+.2f}] (95 % CI), {p['wins']} of {p['episodes']} episodes won",
            file=sys.stderr,
        )
    if out is not None:
        args = ["skylane", "lab", "train", "evaluate", method, *map(str, checkpoints), "--episodes", str(episodes)]
        args += ["--seed", str(seed), "--duration-s", str(duration_s), "--scenario", scenario]
        _write_json(
            out,
            {
                "method": method,
                "command": shlex.join(args),
                "code_version": code_version().label,
                "results": res,
                "paired": paired,
            },
        )


#: What ``plot --data`` keeps of each episode row (the figure's inputs, ε, the value scale, wall time).
COMPACT_FIELDS = (
    "episode",
    "seed",
    "total_return",
    "transport_return",
    "telecom_return",
    "handover_probability",
    "epsilon",
    "q_mean",  # a Q-learner's value scale (its run-away shows here: training_verdict)
    "wall_s",
)


def read_curves(paths: list[Path]) -> list[dict]:
    """Curves from curve.json files (one run each) or from a ``plot --data`` file (a list of runs)."""
    out: list[dict] = []
    for p in paths:
        d = json.loads(Path(p).read_text())
        out.extend(d if isinstance(d, list) else [d])
    return out


def compact(curve: dict) -> dict:
    """A run without its per-episode details beyond :data:`COMPACT_FIELDS` (rounded; a field the run's rows lack,
    as in a compact file written before it was kept, stays absent): what a figure needs. Its ``convergence`` is
    :func:`training_verdict` over its rows, the rule of this version (the same as the curve's own unless the
    curve was written under an older rule)."""
    keep = ("method", "seed", "command", "code_version", "budget", "evaluation", "scenario")
    rows = [
        {k: (round(r[k], 4) if isinstance(r[k], float) else r[k]) for k in COMPACT_FIELDS if k in r}
        for r in curve["episodes"]
    ]
    return {**{k: curve.get(k) for k in keep}, "convergence": training_verdict(curve["episodes"]), "episodes": rows}


@app.command("plot")
def plot_cmd(
    curves: list[Path] = typer.Argument(..., help="curve.json files of 'skylane lab train' runs, or a --data file."),
    out: Path = typer.Option(Path("runs/train/fig8.png"), help="PNG to write."),
    smooth: int = typer.Option(1, min=1, help="Moving average over this many episodes."),
    data_out: Path | None = typer.Option(None, "--data", help="Also write the runs' compact curves here (JSON)."),
) -> None:
    """Fig. 8 from several training runs: mean and min–max band over seeds, one line per method."""
    data = [compact(c) for c in read_curves(curves)]  # each run judged by this version's training_verdict
    plot_curves(data, out, smooth)
    if data_out is not None:
        _write_json(data_out, data, compact_form=True)
    summary = {
        m: {
            "seeds": sorted(d["seed"] for d in data if d["method"] == m),
            "converged": [d.get("convergence", {}).get("converged") for d in data if d["method"] == m],
        }
        for m in sorted({d["method"] for d in data})
    }
    print(json.dumps({"figure": str(out), "methods": summary}))
