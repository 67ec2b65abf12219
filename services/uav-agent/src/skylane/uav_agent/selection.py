"""What an episode's UAVs fly with besides the edge policy: the tele selector (and its DDQN pool) under
``agents.motion_selector: llm``, or the joint policy under ``joint``; chosen from the scenario at assignment.
"""

from __future__ import annotations

from pathlib import Path

from skylane.schemas import ScenarioConfig, TeleSelector

from .ddqn import DdqnConfig, DdqnPool
from .joint import JointPolicy, load_joint_policy
from .tele import DdqnSelector, ExternalSelector, GreedySelector, StaySelector
from .tele_state import n_tele_actions, tele_state_dim

DEFAULT_CHECKPOINT = Path(__file__).parent / "data" / "ddqn_default.pt"


def resolve_checkpoint(name: str | None) -> Path | None:
    """AgentConfig.ddqn_checkpoint → a file: 'default' = the committed one, None = untrained."""
    if name is None:
        return None
    path = DEFAULT_CHECKPOINT if name == "default" else Path(name)
    if not path.is_file():
        raise ValueError(f"DDQN checkpoint {str(path)!r} not found (agents.ddqn_checkpoint={name!r})")
    return path


def tele_selector(
    sc: ScenarioConfig, n_bs: int, pool: DdqnPool | None, external: ExternalSelector | None
) -> tuple[object, DdqnPool | None]:
    """(the episode's tele selector, its DDQN pool or None). ``pool``: a learner pool that persists across
    episodes (training), else AgentConfig.ddqn_checkpoint is loaded; ``external``: the RL environment's
    selector attached to the host, needed by ``agents.tele_selector: external``."""
    kind = sc.agents.tele_selector
    if kind is TeleSelector.stay:
        return StaySelector(), None
    if kind is TeleSelector.greedy:
        return GreedySelector(n_bs), None
    if kind is TeleSelector.external:
        if external is None:
            raise ValueError(
                "agents.tele_selector=external needs an RL environment attached to this host "
                "(skylane.lab.env.SkylaneParallelEnv); a host without one cannot fly the episode"
            )
        return external, None
    if pool is None:
        path = resolve_checkpoint(sc.agents.ddqn_checkpoint)
        if path is None:
            cfg = DdqnConfig(
                obs_dim=tele_state_dim(n_bs),
                n_actions=n_tele_actions(n_bs),
                reward_weights=sc.rewards.tele_weights,
                seed=sc.seed,
            )
            pool = DdqnPool(cfg, shared=sc.agents.ddqn_shared)
        else:
            pool = DdqnPool.load(path, shared=sc.agents.ddqn_shared, seed=sc.seed)
        pool.set_train(sc.agents.ddqn_train)
    if pool.cfg.obs_dim != tele_state_dim(n_bs) or pool.cfg.n_actions != n_tele_actions(n_bs):
        raise ValueError(
            f"DDQN expects {pool.cfg.n_actions - 2} BSs (obs_dim {pool.cfg.obs_dim}) but the episode has "
            f"{n_bs}: set agents.ddqn_checkpoint to null or to a checkpoint trained for B={n_bs}"
        )
    return DdqnSelector(pool), pool


def joint_policy(
    sc: ScenarioConfig, n_bs: int, persistent: JointPolicy | None, external: ExternalSelector | None
) -> JointPolicy:
    """The episode's joint policy: the persistent one (training), else loaded from agents.joint, in train
    mode when agents.ddqn_train (learning within the episode from its checkpoint)."""
    if persistent is not None:
        return persistent
    policy = load_joint_policy(sc.agents.joint, n_bs, seed=sc.seed, shared=sc.agents.ddqn_shared, external=external)
    policy.set_train(sc.agents.ddqn_train)
    return policy
