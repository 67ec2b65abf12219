"""Envelope Q-learning (Yang, Sun & Narasimhan 2019, "A Generalized Algorithm for Multi-Objective
Reinforcement Learning and Policy Adaptation"), in torch, for the ``envelope-morl`` baseline.

Read top to bottom like CleanRL: config, network, schedules, replay, the envelope target, the update.
Written here rather than taken from morl-baselines 1.3.0 (docs/agents.md says why): that package pins
pycddlib 2.1.6 (a source build), imports wandb at module top and drives one environment in its own
``train()``, while here the agent host feeds the learner from a live multi-UAV episode.

One network Q(s, a, w) → R^k conditioned on the preference w (k objectives, w on the simplex):

    act:     a = argmax_a w·Q(s, a, w)                         (ε-greedy in train mode, masked)
    target:  for the transition's w and a set W of sampled preferences (w ∈ W),
             (a*, w*) = argmax_{a', w' ∈ W} w·Q_online(s', a', w')       (the envelope over W)
             y        = r + γ·(1 − terminated)·Q_target(s', a*, w*)       (a vector, R^k)
    loss:    (1 − λ)·‖Q(s, a, w) − y‖² + λ·(w·Q(s, a, w) − w·y)²          (λ: homotopy, 0 → 1)

Each minibatch of B transitions is paired with every w of W (B·|W| rows), as in the paper and
morl-baselines. Acting with the online network and selecting a* with it while the target network
values it is the Double-DQN split of :mod:`.ddqn` carried over.

Checkpoints are ``torch.save`` of plain dicts and load with ``weights_only=True``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .qlearner import QLearner, QLearnerConfig, linear_schedule, mlp

__all__ = [
    "EnvelopeConfig",
    "EnvelopeLearner",
    "MoQNetwork",
    "check_preference",
    "envelope_target",
    "linear_schedule",
    "sample_preferences",
]

CHECKPOINT_FORMAT = 1
CHECKPOINT_KIND = "envelope"

#: Names of the reward vector's components, in order ([R_tran, R_tele, −C_safe, −C_HO]).
REWARD_NAMES = ("R_tran", "R_tele", "-C_safe", "-C_HO")


@dataclass
class EnvelopeConfig(QLearnerConfig):
    """Envelope Q-learning's configuration: :class:`~.qlearner.QLearnerConfig`'s fields (on the joint space: a
    step = a decision) with the defaults redeclared below, and the preference and homotopy fields."""

    lr: float = 3e-4
    """Adam learning rate."""
    batch_size: int = 32
    """Transitions per gradient step (each paired with every sampled preference: 128 rows with |W| = 4)."""
    train_frequency: int = 1
    """Transitions added per gradient step."""
    eps_decay_steps: int = 10_000
    """Transitions over which ε falls linearly."""
    objectives: tuple[int, ...] = (0, 3)
    """Which components of [R_tran, R_tele, −C_safe, −C_HO] are the objectives: by default transport
    efficiency and handover cost, the trade-off the paper describes; (0, 1, 2, 3) is the full vector."""
    eval_preference: tuple[float, ...] = (0.5, 0.5)
    """w the policy acts on in eval mode (one entry per objective, non-negative, summing to 1)."""
    n_weight_samples: int = 4
    """|W|: preferences sampled per gradient step (uniform on the simplex)."""
    homotopy_start: float = 0.0
    """λ at step 0: the loss starts as the vector (Q) error alone."""
    homotopy_end: float = 1.0
    """Final λ: the scalarised (w·Q) error alone."""
    homotopy_steps: int = 10_000
    """Transitions over which λ moves linearly from homotopy_start to homotopy_end."""

    def __post_init__(self) -> None:
        k = len(self.objectives)
        if not k or any(not 0 <= i < len(REWARD_NAMES) for i in self.objectives):
            raise ValueError(f"objectives {self.objectives} must be indices into {REWARD_NAMES}")
        check_preference(self.eval_preference, k, "eval_preference")

    @property
    def n_objectives(self) -> int:
        return len(self.objectives)


def check_preference(w, k: int, name: str = "preference") -> np.ndarray:
    """w as float64 (k,), or ValueError naming ``name`` unless it has k non-negative entries summing to 1."""
    a = np.asarray(w, dtype=np.float64).reshape(-1)
    if a.shape != (k,) or np.any(a < 0) or not np.isclose(a.sum(), 1.0, atol=1e-6):
        raise ValueError(f"{name} {tuple(a.tolist())} must have {k} non-negative entries summing to 1")
    return a


class MoQNetwork(nn.Module):
    """MLP on [s, w]: (n, obs_dim) and (n, k) → (n, n_actions, k) vector action values."""

    def __init__(self, obs_dim: int, n_actions: int, k: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.n_actions, self.k = n_actions, k
        self.net = mlp(obs_dim + k, hidden, n_actions * k)

    def forward(self, obs: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, w], dim=-1)).view(-1, self.n_actions, self.k)


def sample_preferences(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """n preferences (n, k) float32 uniform on the simplex (Dirichlet(1, …, 1))."""
    return rng.dirichlet(np.ones(k), size=n).astype(np.float32)


def envelope_target(
    q_next_online: torch.Tensor,
    q_next_target: torch.Tensor,
    w: torch.Tensor,
    rewards: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """The envelope target y (N, k).

    ``q_next_online`` / ``q_next_target``: (N, |W|, A, k), Q(s'_n, a', w'_j) of the online / target network
    for every candidate preference w'_j; ``w``: (N, k) each transition's own preference; ``rewards``
    (N, k); ``terminated`` (N,). (a*, j*) = argmax over (j, a') of w_n·Q_online(s'_n, a', w'_j), and
    y_n = r_n + γ(1 − terminated_n)·Q_target(s'_n, a*, w'_{j*}). No gradient flows through y."""
    q_next_online, q_next_target = q_next_online.detach(), q_next_target.detach()
    scal = torch.einsum("nk,nwak->nwa", w, q_next_online)
    n, _, a = scal.shape
    best = scal.reshape(n, -1).argmax(dim=1)
    j_star, a_star = best // a, best % a
    v_next = q_next_target[torch.arange(n), j_star, a_star]
    return rewards + gamma * (1.0 - terminated).unsqueeze(1) * v_next


class EnvelopeLearner(QLearner):
    """Q(s, a, w) + target + Adam + replay. ``train_mode`` switches ε, preference draws and learning."""

    cfg: EnvelopeConfig

    def __init__(self, cfg: EnvelopeConfig) -> None:
        super().__init__(cfg, reward_dim=cfg.n_objectives)

    def make_network(self) -> nn.Module:
        c = self.cfg
        return MoQNetwork(c.obs_dim, c.n_actions, c.n_objectives, c.hidden)

    @property
    def homotopy(self) -> float:
        c = self.cfg
        return linear_schedule(self.env_steps, c.homotopy_start, c.homotopy_end, c.homotopy_steps)

    def draw_preferences(self, n: int) -> np.ndarray:
        """Preferences for n UAVs starting an episode: uniform on the simplex in train mode, else eval_preference."""
        if self.train_mode:
            return sample_preferences(n, self.cfg.n_objectives, self.rng)
        return np.tile(np.asarray(self.cfg.eval_preference, dtype=np.float32), (n, 1))

    def q_values(self, states: np.ndarray, prefs: np.ndarray) -> np.ndarray:
        """(n, obs_dim), (n, k) → (n, n_actions, k) online vector values."""
        with torch.no_grad():
            s = torch.as_tensor(np.asarray(states, dtype=np.float32))
            w = torch.as_tensor(np.asarray(prefs, dtype=np.float32))
            return self.q(s, w).numpy()

    def act(self, states: np.ndarray, prefs: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """ε-greedy argmax_a w·Q(s, a, w) (n,) int64; ``mask`` (n, n_actions) bool of allowed actions."""
        q = np.einsum("nak,nk->na", self.q_values(states, prefs), np.asarray(prefs, dtype=np.float32))
        return self.epsilon_greedy(q, mask)

    def update(self) -> dict[str, float]:
        """One gradient step: a minibatch × |W| sampled preferences, the envelope target, the homotopy loss."""
        c = self.cfg
        s, a, r, s2, term = (torch.as_tensor(x) for x in self.replay.sample(c.batch_size, self.rng))
        big_w = torch.as_tensor(sample_preferences(c.n_weight_samples, c.n_objectives, self.rng))
        nw, b, k = c.n_weight_samples, c.batch_size, c.n_objectives
        with torch.no_grad():
            # Q(s'_i, ·, w'_j) for every transition i and candidate j, once: the B·|W| rows below share them
            s2_all = s2.unsqueeze(1).expand(b, nw, c.obs_dim).reshape(-1, c.obs_dim)
            w_all = big_w.unsqueeze(0).expand(b, nw, k).reshape(-1, k)
            q_on = self.q(s2_all, w_all).view(b, nw, c.n_actions, k).repeat(nw, 1, 1, 1)
            q_tg = self.q_target(s2_all, w_all).view(b, nw, c.n_actions, k).repeat(nw, 1, 1, 1)
        # row j·B + i pairs transition i with preference j
        w = big_w.repeat_interleave(b, dim=0)
        s, a, r, term = s.repeat(nw, 1), a.repeat(nw), r.repeat(nw, 1), term.repeat(nw)
        n = nw * b
        y = envelope_target(q_on, q_tg, w, r, term, c.gamma)
        q_sa = self.q(s, w)[torch.arange(n), a]
        lam = self.homotopy
        vec_loss = nn.functional.mse_loss(q_sa, y)
        scal_loss = nn.functional.mse_loss((w * q_sa).sum(1), (w * y).sum(1))
        loss = (1.0 - lam) * vec_loss + lam * scal_loss
        grad_norm = self.apply(loss)
        self.last_metrics = {
            "losses/loss": loss.item(),
            "losses/vector_loss": vec_loss.item(),
            "losses/scalarised_loss": scal_loss.item(),
            "losses/grad_norm": float(grad_norm),
            "charts/homotopy": lam,
            "charts/epsilon": self.epsilon,
        }
        return self.last_metrics

    # persistence ------------------------------------------------------------------------------------
    def save(self, path: str | Path, meta: dict | None = None) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(
            {
                "format": CHECKPOINT_FORMAT,
                "kind": CHECKPOINT_KIND,
                "config": self.cfg.to_dict(),
                "q": self.q.state_dict(),
                "q_target": self.q_target.state_dict(),
                "counters": {"env_steps": self.env_steps, "grad_steps": self.grad_steps},
                "meta": meta or {},
            },
            path,
        )
        return path

    @classmethod
    def load(cls, path: str | Path, seed: int | None = None) -> EnvelopeLearner:
        blob = torch.load(Path(path), weights_only=True, map_location="cpu")
        ok = isinstance(blob, dict) and blob.get("kind") == CHECKPOINT_KIND and blob.get("format") == CHECKPOINT_FORMAT
        if not ok:
            raise ValueError(f"{path}: not a Skylane Envelope checkpoint (kind {CHECKPOINT_KIND!r}, format 1)")
        cfg = EnvelopeConfig.from_dict(blob["config"])
        if seed is not None:
            cfg.seed = seed
        ln = cls(cfg)
        ln.q.load_state_dict(blob["q"])
        ln.q_target.load_state_dict(blob["q_target"])
        counters = blob.get("counters", {})
        ln.env_steps, ln.grad_steps = int(counters.get("env_steps", 0)), int(counters.get("grad_steps", 0))
        ln.resumed = ln.grad_steps > 0
        ln.meta = blob.get("meta", {})
        return ln
