"""Learning as in Algorithm 2, as a per-method switch of a sweep.

A method's ``learning`` (:class:`LearningMode`) says whether its learned policy learns while it is
evaluated:

* ``off`` (every shipped method): it acts from its checkpoint (greedy; the tele DDQN of the framework, the
  joint policy of a baseline); episodes are independent of each other and of their order.
* ``episode``: it learns online within each episode, starting from its checkpoint in every episode
  (``agents.ddqn_train: true``): the episode loads the checkpoint afresh, so episodes stay independent of
  order and can run on any worker.
* ``carried``: the learner (network, target, optimizer, replay, ε) is carried from one episode to the next.
  Then an episode depends on every episode before it, so the cell's episodes run only as **one serial chain
  in the fixed seed order** (seed index 0, 1, …) in one worker (:func:`skylane.lab.chain.run_chain`), and
  every record says so (``EpisodeRecord.learning``: mode, position in the chain, the learner's transitions
  so far). A chain starts from the shipped checkpoint, with a learner seeded by the chain's first scenario
  seed, so it is reproducible from (experiment, method, M).

Variants are derived by name from any registered method (:func:`variant`): ``<method>-learn`` and
``<method>-carried`` (e.g. ``ddqn-joint-carried``), so an experiment lists them like any other method. A
variant of a method whose scenario runs no learner (neither a joint ddqn / envelope policy nor the ddqn tele
selector) is refused when its scenario is built.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from skylane.schemas import ScenarioConfig


class LearningMode(str, Enum):
    off = "off"
    episode = "episode"
    carried = "carried"


#: Name suffix of a derived variant → its mode.
SUFFIXES: dict[str, LearningMode] = {"-learn": LearningMode.episode, "-carried": LearningMode.carried}

LABELS = {
    LearningMode.episode: "learning within each episode",
    LearningMode.carried: "learning carried across episodes: serial chain in seed order",
}


class LearningInfo(BaseModel):
    """What an episode record says about learning (None in a record: the policy did not learn)."""

    model_config = ConfigDict(extra="forbid")

    mode: LearningMode
    chain_index: int | None = Field(default=None, ge=0, description="carried: position in the chain (seed index).")
    chain_start_seed: int | None = Field(
        default=None, description="carried: scenario seed of the chain's first episode."
    )
    learner_env_steps: int | None = Field(
        default=None,
        ge=0,
        description="carried: the learner's transition counter at the end of this episode (its checkpoint's count "
        "included: where its ε schedule stands).",
    )


def learner_kind(sc: ScenarioConfig) -> str | None:
    """'joint' (a ddqn / envelope joint policy), 'tele' (the ddqn tele selector) or None: what learns in ``sc``
    when agents.ddqn_train is on."""
    a = sc.agents
    if a.motion_selector.value == "joint":
        return "joint" if a.joint.algorithm.value in ("ddqn", "envelope") else None
    return "tele" if a.tele_selector.value == "ddqn" else None


def split_name(name: str) -> tuple[str, LearningMode] | None:
    """(base method name, mode) of a variant name, or None."""
    for suffix, mode in SUFFIXES.items():
        if name.endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)], mode
    return None


def carried_learner(host: Any, sc: ScenarioConfig) -> tuple[Callable[[], int], Callable[[], None]]:
    """Hand ``host`` (an AgentHost) one learner, in train mode, that persists across its episodes: the policy
    ``sc`` configures, loaded from its checkpoint (or untrained for a null checkpoint) and seeded by
    ``sc.seed``. Returns (the learner's transition counter, detach)."""
    from skylane.uav_agent.ddqn import DdqnConfig, DdqnPool
    from skylane.uav_agent.host import resolve_checkpoint
    from skylane.uav_agent.joint import load_joint_policy
    from skylane.uav_agent.tele_state import n_tele_actions, tele_state_dim

    kind = learner_kind(sc)
    n_bs = sc.channel.n_bs
    if kind == "joint":
        pol = load_joint_policy(sc.agents.joint, n_bs, seed=sc.seed, shared=sc.agents.ddqn_shared)
        pol.set_train(True)
        host.joint = pol

        def steps() -> int:
            ln = getattr(pol, "learner", None)
            if ln is not None:  # envelope
                return int(ln.env_steps)
            return int(sum(x.env_steps for x in pol.pool.learners.values()))

        def detach() -> None:
            host.joint = None

        return steps, detach
    if kind == "tele":
        path = resolve_checkpoint(sc.agents.ddqn_checkpoint)
        if path is None:
            cfg = DdqnConfig(obs_dim=tele_state_dim(n_bs), n_actions=n_tele_actions(n_bs), seed=sc.seed)
            pool = DdqnPool(cfg, shared=sc.agents.ddqn_shared)
        else:
            pool = DdqnPool.load(path, shared=sc.agents.ddqn_shared, seed=sc.seed)
        pool.set_train(True)
        host.ddqn = pool

        def detach_tele() -> None:
            host.ddqn = None

        return lambda: int(sum(x.env_steps for x in pool.learners.values())), detach_tele
    raise ValueError(
        f"scenario {sc.name!r} runs no learner (motion_selector {sc.agents.motion_selector.value}, tele_selector "
        f"{sc.agents.tele_selector.value}): carried learning needs a joint ddqn/envelope policy or the ddqn "
        "tele selector"
    )
