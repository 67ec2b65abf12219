"""The learned joint policies of ``agents.motion_selector: joint``: each UAV's intent × tele action.

* ``ddqn-joint`` (:class:`DdqnJoint`): the tele DDQN's Double DQN (:mod:`.ddqn`, one implementation) over
  the joint space, one network shared by the UAVs of a host, on the scalar reward w·R with
  w = ``DdqnConfig.reward_weights`` of its checkpoint (:data:`JOINT_REWARD_WEIGHTS` when trained here).
* ``envelope-morl`` (:class:`EnvelopeJoint`): Envelope Q-learning (:mod:`.envelope`) on the objectives of its
  checkpoint (default [R_tran, −C_HO]), acting at a preference vector.
* ``external`` (:class:`ExternalJoint`): the actions come from an RL environment's ``step()``.

The host (:mod:`.host`) asks the policy every ``period_ticks`` (T_LLM by default) with the joint state of
:mod:`.joint_state`, hands each chosen intent to the motion decoder G and applies the tele action on that
tick, and completes each decision step's transition with the mean per-tick reward vector over the ticks it
covered and the next decision's state (terminated when the UAV stopped flying: a crash, its mission done,
out of the airspace; dropped unfinished at the episode's end, a truncation).

**An arrival is an absorbing goal, not an end of reward.** Every tick of flight earns R_tele > 0 (and near the
target R_tran > 0), so a plain terminal transition at mission completion would value arriving at 0 from then
on, below flying on: a learner would learn *not* to complete its mission. A step that ends in an arrival
(:func:`arrived_mask`) is therefore valued as if the UAV held at its target receiving that step's reward r
forever: the learner is given r/(1 − γ) (= r + γ·r/(1 − γ)) with ``terminated`` = 1 (:func:`absorbing_reward`).
A crash or leaving the airspace stays a plain terminal (it forfeits the future, as it should).
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from skylane.schemas import ObservationBatch
from skylane.schemas.intents import CATALOGUE_VERSION, joint_action_count
from skylane.schemas.joint_config import JointAlgorithm, JointPolicyConfig

from .checkpoints import LABELS, resolve_joint_checkpoint
from .ddqn import DdqnConfig, DdqnPool
from .envelope import EnvelopeConfig, EnvelopeLearner, check_preference
from .joint_state import JOINT_STATE_VERSION, joint_state_dim
from .qlearner import QLearnerConfig
from .tele import ExternalSelector

#: w of ddqn-joint's scalar reward w·R over [R_tran, R_tele, −C_safe, −C_HO] (the paper gives α inside R_tran
#: and η for the HAPS, no w for the 4-vector). Chosen so that the scalar ranks the UAV's job, getting to its
#: target, above loitering in good coverage, and each term still counts: R_tran lies in [−0.3, 0.75] per tick
#: (w 1); R_tele is 0–30 Mb/s (w 0.01 → ≤ 0.3: a few Mb/s more for a second is worth less than a second of
#: progress toward the target, and a handover, w 1, pays off only for ~100 Mb/s·ticks more); C_safe is 0 or 100
#: per tick of a separation violation (w 0.1 → −10, more than any second of the other terms). Measured
#: (docs/agents.md): with w = (1, 1, 1, 1), R_tele was ~99 % of the sum and the learner learned handovers and
#: no flying; with w_tele = 0.1 it still learned the telecom side and not the flying (completion 0.01–0.08 over
#: episodes 40–75 of 60 s): staying in good coverage (0.1·R_tele ≈ 1.2 per tick) presumably paid more.
#: Stored in the checkpoint as DdqnConfig.reward_weights, which is what the learner reads.
JOINT_REWARD_WEIGHTS = (1.0, 0.01, 0.1, 1.0)

#: The decision-step discount of both joint learners: 0.9 per decision (at T_LLM = 1 s an effective horizon
#: of ~10 s, which holds a lane change and the approach of a crossing UAV).
JOINT_GAMMA = 0.9

#: Decisions over which both joint learners' ε falls from 1 to 0.05: ~33 training episodes of 60 s at M = 10
#: (600 decisions each), about a tenth of a shipped run (docs/agents.md).
JOINT_EPS_DECAY_STEPS = 20_000

#: Metres beyond target_radius_m (plus one tick of flight) within which a UAV's last observed position counts
#: as an arrival when it stops flying (:func:`arrived_mask`): its last observation is one tick before the stop.
ARRIVAL_TOLERANCE_M = 1.0


class JointPolicy(Protocol):
    label: str

    def start(self, uav_ids: list[int]) -> None:
        """These UAVs make their first decision of an episode."""

    def act(self, uav_ids: list[int], states: np.ndarray, mask: np.ndarray, batch: ObservationBatch) -> np.ndarray:
        """Joint action indices (n,) int64 for states (n, joint_state_dim(B)), mask (n, N_INTENTS·(B+2))."""
        ...

    def observe(
        self,
        uav_ids: list[int],
        s: np.ndarray,
        a: np.ndarray,
        r: np.ndarray,
        s2: np.ndarray,
        terminated: np.ndarray,
        arrived: np.ndarray | None = None,
    ) -> None:
        """n finished decision steps: r (n, 4) the mean reward vector [R_tran, R_tele, −C_safe, −C_HO];
        ``arrived`` (n,) bool: terminal steps that ended in the UAV's arrival (an absorbing goal)."""

    def set_train(self, train: bool) -> None: ...


def arrived_mask(kin: np.ndarray, targets: np.ndarray, sim) -> np.ndarray:
    """(n,) bool: UAVs that stopped flying at their target, from their last observed kinematics ``kin``
    (n, 12: position, velocity, …) and ``targets`` (n, 3): within target_radius_m + one tick of flight +
    :data:`ARRIVAL_TOLERANCE_M` (the stop came one tick after that observation). ``sim``: the SimConfig."""
    kin, targets = np.asarray(kin, dtype=np.float64), np.asarray(targets, dtype=np.float64)
    d = np.linalg.norm(kin[:, 0:3] - targets, axis=1)
    reach = sim.target_radius_m + np.linalg.norm(kin[:, 3:6], axis=1) * sim.tick_s + ARRIVAL_TOLERANCE_M
    return d <= reach


def absorbing_reward(r: np.ndarray, arrived: np.ndarray | None, gamma: float) -> np.ndarray:
    """r (n,) or (n, k) with the rows of ``arrived`` steps replaced by r/(1 − γ): the value of holding at the
    target with that reward forever (the module docstring says why). A copy; r itself is not changed."""
    out = np.array(r, dtype=np.float64, copy=True)
    if arrived is not None and len(out):
        m = np.asarray(arrived, dtype=bool)
        out[m] = out[m] / (1.0 - gamma)
    return out


def joint_ddqn_config(n_bs: int, seed: int = 0, **overrides) -> DdqnConfig:
    """The ddqn-joint learner's configuration: DdqnConfig's defaults except for the joint space, the reward
    weights, the decision-step discount, one gradient step per transition (decisions are 20× rarer than
    ticks) and an ε schedule over :data:`JOINT_EPS_DECAY_STEPS` decisions. Replay and target period are the
    shared QLearnerConfig values its shipped checkpoint was trained with (50k, 250), not the tele DDQN's, and no
    value clip (not tried on this learner)."""
    base = {
        "buffer_size": QLearnerConfig.buffer_size,
        "target_update_interval": QLearnerConfig.target_update_interval,
        "obs_dim": joint_state_dim(n_bs),
        "n_actions": joint_action_count(n_bs),
        "reward_weights": JOINT_REWARD_WEIGHTS,
        "gamma": JOINT_GAMMA,
        "train_frequency": 1,
        "eps_decay_steps": JOINT_EPS_DECAY_STEPS,
        "value_clip": False,
        "seed": seed,
    }
    return DdqnConfig(**{**base, **overrides})


def envelope_config(n_bs: int, seed: int = 0, **overrides) -> EnvelopeConfig:
    """The envelope-morl learner's configuration: EnvelopeConfig's defaults on the joint space, with the
    decision-step discount and ε schedule of ddqn-joint."""
    base = {
        "obs_dim": joint_state_dim(n_bs),
        "n_actions": joint_action_count(n_bs),
        "gamma": JOINT_GAMMA,
        "eps_decay_steps": JOINT_EPS_DECAY_STEPS,
        "seed": seed,
    }
    return EnvelopeConfig(**{**base, **overrides})


def checkpoint_meta(n_bs: int, algorithm: JointAlgorithm, **extra) -> dict:
    """What every joint checkpoint records about the space it acts in (checked by :func:`load_joint_policy`)."""
    return {
        "action_space": "joint",
        "algorithm": algorithm.value,
        "n_bs": n_bs,
        "n_actions": joint_action_count(n_bs),
        "catalogue_version": CATALOGUE_VERSION,
        "state_version": JOINT_STATE_VERSION,
        **extra,
    }


class DdqnJoint:
    """ddqn-joint: argmax_a Q(s, a) over the allowed joint actions (ε-greedy in train mode)."""

    label = LABELS[JointAlgorithm.ddqn]

    def __init__(self, pool: DdqnPool) -> None:
        self.pool = pool
        self.w = np.asarray(pool.cfg.reward_weights, dtype=np.float64)

    def start(self, uav_ids: list[int]) -> None:
        pass

    def act(self, uav_ids, states, mask, batch) -> np.ndarray:
        out = np.zeros(len(uav_ids), dtype=np.int64)
        for learner, rows in self.pool.groups(list(uav_ids)):
            out[rows] = learner.act(states[rows], mask[rows])
        return out

    def observe(self, uav_ids, s, a, r, s2, terminated, arrived=None) -> None:
        scalar = absorbing_reward(np.asarray(r, dtype=np.float64) @ self.w, arrived, self.pool.cfg.gamma)
        scalar = scalar.astype(np.float32)
        for learner, g in self.pool.groups(list(uav_ids)):
            learner.observe(s[g], a[g], scalar[g], s2[g], np.asarray(terminated, dtype=np.float32)[g])

    def set_train(self, train: bool) -> None:
        self.pool.set_train(train)


class EnvelopeJoint:
    """envelope-morl: argmax_a w·Q(s, a, w) at each UAV's preference w.

    ``explore_preferences`` (training from scratch, ``skylane lab train envelope-morl``): in train mode every
    UAV draws its own w uniformly on the simplex when it starts an episode, so the network learns the whole
    front. Otherwise every UAV acts on ``preference`` (default: the checkpoint's eval_preference), also while
    it learns online within an episode."""

    label = LABELS[JointAlgorithm.envelope]

    def __init__(self, learner: EnvelopeLearner, preference=None, *, explore_preferences: bool = False) -> None:
        self.learner = learner
        k = learner.cfg.n_objectives
        pref = learner.cfg.eval_preference if preference is None else preference
        self.preference = check_preference(pref, k, "agents.joint.preference").astype(np.float32)
        self.explore_preferences = explore_preferences
        self._w: dict[int, np.ndarray] = {}
        self.objectives = np.asarray(learner.cfg.objectives, dtype=np.int64)

    def start(self, uav_ids: list[int]) -> None:
        if self.explore_preferences and self.learner.train_mode:
            draws = self.learner.draw_preferences(len(uav_ids))
        else:
            draws = np.tile(self.preference, (len(uav_ids), 1))
        for u, w in zip(uav_ids, draws, strict=True):
            self._w[u] = w

    def prefs(self, uav_ids) -> np.ndarray:
        """(n, k) the preference each UAV acts on."""
        if not len(uav_ids):
            return np.zeros((0, len(self.preference)), dtype=np.float32)
        return np.stack([self._w.get(u, self.preference) for u in uav_ids]).reshape(len(uav_ids), -1)

    def act(self, uav_ids, states, mask, batch) -> np.ndarray:
        return np.asarray(self.learner.act(states, self.prefs(uav_ids), mask), dtype=np.int64)

    def observe(self, uav_ids, s, a, r, s2, terminated, arrived=None) -> None:
        rk = absorbing_reward(np.asarray(r, dtype=np.float64)[:, self.objectives], arrived, self.learner.cfg.gamma)
        rk = rk.astype(np.float32)
        self.learner.observe(s, a, rk, s2, np.asarray(terminated, dtype=np.float32))

    def set_train(self, train: bool) -> None:
        self.learner.train_mode = train


class ExternalJoint:
    """The joint actions come from an RL environment's ``step()`` (skylane.lab.env, action_space 'joint'),
    through the same hand-off as the tele actions (:class:`~skylane.uav_agent.tele.ExternalSelector`)."""

    label = LABELS[JointAlgorithm.external]

    def __init__(self, selector: ExternalSelector) -> None:
        self.selector = selector

    def start(self, uav_ids) -> None:
        pass

    def act(self, uav_ids, states, mask, batch) -> np.ndarray:
        return self.selector.select(uav_ids, states, mask, batch, None)

    def observe(self, uav_ids, s, a, r, s2, terminated, arrived=None) -> None:
        pass

    def set_train(self, train: bool) -> None:
        pass

    def finals(self, batch: ObservationBatch) -> None:
        self.selector.finals(batch)


def _check_meta(meta: dict, path: Path, n_bs: int, algorithm: JointAlgorithm) -> None:
    want = checkpoint_meta(n_bs, algorithm)
    bad = [f"{k} {meta.get(k)!r} (episode: {want[k]!r})" for k in want if meta.get(k) != want[k]]
    if bad:
        raise ValueError(
            f"joint checkpoint {path} does not fit this episode: {', '.join(bad)}; set agents.joint.checkpoint "
            f"to null or to a checkpoint trained for B={n_bs} ('skylane lab train {LABELS[algorithm]}')"
        )


def load_joint_policy(
    cfg: JointPolicyConfig, n_bs: int, *, seed: int, shared: bool = True, external: ExternalSelector | None = None
) -> JointPolicy:
    """The joint policy an episode's ``agents.joint`` names, in eval mode (the host sets train mode)."""
    if cfg.algorithm is JointAlgorithm.external:
        if external is None:
            raise ValueError(
                "agents.joint.algorithm=external needs an RL environment attached to this host "
                "(skylane.lab.env.SkylaneParallelEnv with action_space 'joint')"
            )
        return ExternalJoint(external)
    path = resolve_joint_checkpoint(cfg)
    if cfg.algorithm is JointAlgorithm.ddqn:
        if path is None:
            return DdqnJoint(DdqnPool(joint_ddqn_config(n_bs, seed), shared=shared))
        pool = DdqnPool.load(path, shared=shared, seed=seed)
        _check_meta(pool.meta, path, n_bs, cfg.algorithm)
        return DdqnJoint(pool)
    if path is None:
        return EnvelopeJoint(EnvelopeLearner(envelope_config(n_bs, seed)), cfg.preference)
    try:
        learner = EnvelopeLearner.load(path, seed=seed)
    except ValueError as exc:
        raise ValueError(f"{exc} (agents.joint.checkpoint={cfg.checkpoint!r})") from None
    _check_meta(learner.meta, path, n_bs, cfg.algorithm)
    return EnvelopeJoint(learner, cfg.preference)
