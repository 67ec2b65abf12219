"""``skylane lab train ddqn``: train the tele DDQN through real episodes (the sim's episode runner).

Every tier runs in this process on one Zenoh session (the in-process deployment: the same service
classes as ``make demo``); the uav-agent host is handed one persistent :class:`DdqnPool` in train mode,
so the network, its replay buffer and ε carry over from episode to episode. Each training episode uses
its own seed (new missions and fading); after training, the greedy policy (ε = 0) is evaluated on
held-out seeds beside the ``greedy`` and ``stay`` selectors. Writes the checkpoint, the curve as JSON
and as a PNG.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import typer

from skylane.schemas import EpisodeStart, ScenarioConfig, TeleSelector, scenarios
from skylane.uav_agent.ddqn import DdqnConfig, DdqnPool
from skylane.uav_agent.host import DEFAULT_CHECKPOINT
from skylane.uav_agent.tele_state import n_tele_actions, tele_state_dim

log = logging.getLogger("skylane.lab.train")

app = typer.Typer(help="Train the agents' learned parts.", no_args_is_help=True)

#: Services an episode needs besides the runner (no memory-store: the agents keep their pools in-process).
SERVICES = ("channel", "haps-meta", "uav-agent")
IN_PROCESS_MEMORY = {"uav-agent": {"memory": "inprocess"}, "haps-meta": {"memory": "inprocess"}}

METRICS = ("telecom_reward", "handover_probability", "avg_data_rate_mbps", "haps_capacity_violation_pct")


@dataclass
class TrainResult:
    episodes: list[dict] = field(default_factory=list)
    evaluation: dict[str, dict] = field(default_factory=dict)
    checkpoint: str = ""
    config: dict = field(default_factory=dict)


def _scenario(
    base: ScenarioConfig, seed: int, duration_s: float, selector: TeleSelector, train: bool
) -> ScenarioConfig:
    d = base.model_dump()
    d["seed"], d["duration_s"] = seed, duration_s
    d["agents"].update(tele_selector=selector.value, ddqn_train=train, ddqn_checkpoint=None)
    return ScenarioConfig.model_validate(d)


def run_one(stack, sc: ScenarioConfig, episode_id: str, runs_dir: Path) -> dict:
    from skylane.sim.episode import EpisodeRunner

    res = EpisodeRunner(
        stack.bus, EpisodeStart(episode_id=episode_id, scenario=sc, runs_dir=str(runs_dir)), publish_world=False
    ).run()
    if res.state.value != "completed":
        raise RuntimeError(f"episode {episode_id} {res.state.value}: {res.reason}")
    return res.metrics


def train_ddqn(
    base: ScenarioConfig,
    cfg: DdqnConfig,
    *,
    episodes: int,
    duration_s: float,
    eval_seeds: list[int],
    runs_dir: Path,
    on_episode=None,
) -> tuple[DdqnPool, TrainResult]:
    """Train a shared DDQN for ``episodes`` episodes of ``duration_s``; evaluate on ``eval_seeds``."""
    from .stack import InProcessStack

    pool = DdqnPool(cfg, shared=True)
    out = TrainResult(config=cfg.to_dict())
    with InProcessStack(services=SERVICES, settings_overrides=IN_PROCESS_MEMORY) as stack:
        host = stack["uav-agent"].host
        host.ddqn = pool
        for e in range(episodes):
            pool.set_train(True)
            ln = pool.learner(0)
            r0, n0, t0 = ln.reward_sum, ln.env_steps, time.monotonic()
            sc = _scenario(base, base.seed + 1000 + e, duration_s, TeleSelector.ddqn, train=True)
            m = run_one(stack, sc, f"train-ddqn-{e:04d}", runs_dir)
            n = ln.env_steps - n0
            row = {
                "episode": e,
                "seed": sc.seed,
                "ddqn_reward": (ln.reward_sum - r0) / max(n, 1),
                "transitions": n,
                "grad_steps": ln.grad_steps,
                "epsilon": ln.epsilon,
                "td_loss": ln.last_metrics.get("losses/td_loss"),
                "wall_s": time.monotonic() - t0,
                **{k: m.get(k) for k in METRICS},
            }
            out.episodes.append(row)
            if on_episode:
                on_episode(row)
        pool.set_train(False)
        for selector in (TeleSelector.ddqn, TeleSelector.greedy, TeleSelector.stay):
            rows = []
            for s in eval_seeds:
                sc = _scenario(base, s, duration_s, selector, train=False)
                host.ddqn = pool if selector is TeleSelector.ddqn else None
                rows.append(run_one(stack, sc, f"eval-{selector.value}-{s}", runs_dir))
            out.evaluation[selector.value] = {k: sum(r[k] for r in rows) / len(rows) for k in METRICS}
        host.ddqn = None
    return pool, out


def plot_curve(result: TrainResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eps = [r["episode"] for r in result.episodes]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(eps, [r["ddqn_reward"] for r in result.episodes], marker="o", label="DDQN reward R_tele − C_HO")
    ax[0].plot(eps, [r["telecom_reward"] for r in result.episodes], marker=".", label="telecom reward WR (Mb/s)")
    for name, style in (("greedy", "--"), ("stay", ":")):
        if name in result.evaluation:
            ax[0].axhline(result.evaluation[name]["telecom_reward"], ls=style, color="gray", label=f"{name} WR (eval)")
    if "ddqn" in result.evaluation:
        ax[0].axhline(result.evaluation["ddqn"]["telecom_reward"], ls="-", color="C2", label="trained DDQN WR (eval)")
    ax[0].set_xlabel("training episode")
    ax[0].set_ylabel("mean per UAV-tick")
    ax[0].legend(fontsize=7)
    ax[1].plot(eps, [r["handover_probability"] for r in result.episodes], marker="o", color="C3")
    ax[1].set_xlabel("training episode")
    ax[1].set_ylabel("handover probability (per UAV-tick)")
    ax2 = ax[1].twinx()
    ax2.plot(eps, [r["epsilon"] for r in result.episodes], color="C7", ls="--")
    ax2.set_ylabel("ε (dashed)")
    fig.suptitle("skylane lab train ddqn — tele DDQN on the default scenario (rule-based flight)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


@app.command("ddqn")
def ddqn_cmd(
    scenario: str = typer.Option("default", help="Shipped scenario name or YAML file to train on."),
    episodes: int = typer.Option(16, min=1, help="Training episodes."),
    duration_s: float = typer.Option(30.0, help="Flight time per episode, s."),
    eval_seeds: int = typer.Option(2, min=1, help="Held-out evaluation episodes per selector."),
    seed: int = typer.Option(0, help="Seeds the network, ε draws and replay sampling."),
    out: Path = typer.Option(DEFAULT_CHECKPOINT, help="Checkpoint to write."),
    curve: Path = typer.Option(Path("docs/ddqn-training.png"), help="Training curve PNG; JSON beside it."),
    runs_dir: Path = typer.Option(Path("runs/train"), help="Per-episode artifacts."),
    eps_decay_steps: int = typer.Option(20_000, help="Transitions over which ε falls to its end value."),
) -> None:
    """Train the DDQN tele selector through real episodes and write checkpoint + training curve."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    p = Path(scenario)
    base = ScenarioConfig.from_yaml(p) if p.suffix in (".yaml", ".yml") else scenarios.load(scenario)
    n_bs = base.channel.n_bs
    cfg = DdqnConfig(
        obs_dim=tele_state_dim(n_bs), n_actions=n_tele_actions(n_bs), seed=seed, eps_decay_steps=eps_decay_steps
    )
    console = Console()
    bar = Progress(
        TextColumn("[bold]train ddqn"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} episodes"),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        console=console,
    )
    task = bar.add_task("train", total=episodes, info="")

    def on_episode(row: dict) -> None:
        bar.update(
            task,
            advance=1,
            info=f"R {row['ddqn_reward']:.2f}  WR {row['telecom_reward']:.2f} Mb/s  "
            f"HO {row['handover_probability']:.4f}  ε {row['epsilon']:.2f}",
        )

    with bar:
        pool, result = train_ddqn(
            base,
            cfg,
            episodes=episodes,
            duration_s=duration_s,
            eval_seeds=[base.seed + 10_000 + i for i in range(eval_seeds)],
            runs_dir=runs_dir,
            on_episode=on_episode,
        )
    meta = {"scenario": base.name, "episodes": episodes, "duration_s": duration_s, "evaluation": result.evaluation}
    result.checkpoint = str(pool.save(out, meta=meta))
    curve_json = curve.with_suffix(".json")
    curve_json.parent.mkdir(parents=True, exist_ok=True)
    curve_json.write_text(json.dumps(result.__dict__, indent=2) + "\n")
    plot_curve(result, curve)
    for name, m in result.evaluation.items():
        console.print(f"eval {name:6s}: " + "  ".join(f"{k}={v:.4f}" for k, v in m.items()))
    console.print(f"checkpoint {result.checkpoint}; curve {curve} and {curve_json}")
