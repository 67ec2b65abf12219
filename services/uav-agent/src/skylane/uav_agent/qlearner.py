"""What the value-based learners share: the configuration fields, replay, the ε schedule and ε-greedy choice,
and the set-up of network, target, optimizer and counters. One implementation for both the Double DQN
(:mod:`.ddqn`: the tele DDQN and ddqn-joint) and Envelope Q-learning (:mod:`.envelope`: envelope-morl); each
of those adds its own network, target and update.

A learner's life: ``train_mode`` on → ``act`` is ε-greedy (ε linear from eps_start to eps_end over
eps_decay_steps stored transitions), ``observe`` stores transitions and runs one gradient step per
``train_frequency`` of them once ``learning_starts`` are stored (a learner loaded from a trained checkpoint,
``resumed``, starts after one batch); every ``target_update_interval`` gradient steps the target network is a
hard copy of the online one. ``train_mode`` off → greedy (ε = eps_eval), nothing stored.
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, field, fields

import numpy as np
import torch
from torch import nn

from .qnet_kernel import masked_argmax
from .qnet_kernel import warm_up as warm_kernels


@dataclass
class QLearnerConfig:
    obs_dim: int
    """Length of the state vector (tele: tele_state_dim(B); joint: joint_state_dim(B))."""
    n_actions: int
    """Discrete actions (tele: 2 + B; joint: N_INTENTS · (B + 2))."""
    hidden: tuple[int, ...] = (128, 128)
    """Hidden layer widths of the MLP (ReLU)."""
    lr: float = 5e-4
    """Adam learning rate."""
    gamma: float = 0.8
    """Discount per step (tele DDQN: per tick of 0.05 s, ~5 ticks of horizon; joint learners: per decision)."""
    batch_size: int = 64
    """Transitions per gradient step."""
    buffer_size: int = 50_000
    """Uniform replay capacity (transitions, ring buffer)."""
    learning_starts: int = 1_000
    """Transitions stored before the first gradient step of a fresh network (a resumed one: one batch)."""
    train_frequency: int = 4
    """Transitions added per gradient step (a host adding n transitions per tick makes n/train_frequency)."""
    target_update_interval: int = 250
    """Gradient steps between hard copies online → target."""
    eps_start: float = 1.0
    """ε at step 0 (train mode)."""
    eps_end: float = 0.05
    """Final ε (train mode)."""
    eps_decay_steps: int = 20_000
    """Transitions over which ε falls linearly from eps_start to eps_end."""
    eps_eval: float = 0.0
    """ε in eval mode (0 = greedy)."""
    max_grad_norm: float = 10.0
    """Gradient-norm clip."""
    seed: int = 0
    """Seeds network init, ε draws (and the Envelope's preference draws) and replay sampling."""
    torch_threads: int = 1
    """torch intra-op threads (process-wide). For these tiny MLPs more threads only spin (``bench/ddqn.py``
    compares one and two threads; docs/benchmarks.md)."""

    def to_dict(self) -> dict:
        """Plain JSON-able values (tuples as lists): what a checkpoint stores."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict):
        """The config a checkpoint stored; a field this version does not know is an error naming it."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown {cls.__name__} fields in checkpoint: {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def linear_schedule(step: int, start: float, end: float, steps: int) -> float:
    """start → end linearly over ``steps``, then flat."""
    return start + min(step / max(steps, 1), 1.0) * (end - start)


def mlp(width: int, hidden: tuple[int, ...], out: int) -> nn.Sequential:
    """Linear–ReLU layers of ``hidden`` widths, then a linear output of ``out``."""
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, out))
    return nn.Sequential(*layers)


@dataclass
class ReplayBuffer:
    """Uniform ring buffer of (s, a, r, s', terminated); arrays (capacity, …). ``reward_dim`` 0 stores scalar
    rewards (capacity,); k > 0 stores reward vectors (capacity, k) (the Envelope learner's objectives)."""

    capacity: int
    obs_dim: int
    reward_dim: int = 0
    obs: np.ndarray = field(init=False)
    next_obs: np.ndarray = field(init=False)
    actions: np.ndarray = field(init=False)
    rewards: np.ndarray = field(init=False)
    terminated: np.ndarray = field(init=False)
    pos: int = 0
    size: int = 0

    def __post_init__(self) -> None:
        self.obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self.actions = np.zeros(self.capacity, dtype=np.int64)
        shape = (self.capacity, self.reward_dim) if self.reward_dim else (self.capacity,)
        self.rewards = np.zeros(shape, dtype=np.float32)
        self.terminated = np.zeros(self.capacity, dtype=np.float32)

    def add(self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s2: np.ndarray, term: np.ndarray) -> None:
        """Add n transitions: s, s2 (n, obs_dim); a, term (n,); r (n,) or (n, reward_dim)."""
        n = len(a)
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx], self.actions[idx], self.rewards[idx] = s, a, r
        self.next_obs[idx], self.terminated[idx] = s2, term
        self.pos = int((self.pos + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        idx = rng.integers(0, self.size, size=batch_size)
        return self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], self.terminated[idx]


class QLearner(ABC):
    """Online network + target + Adam + replay + ε-greedy + counters. A subclass builds its network
    (:meth:`make_network`) and implements :meth:`update` (one gradient step, ending in :meth:`apply`)."""

    def __init__(self, cfg: QLearnerConfig, reward_dim: int = 0) -> None:
        self.cfg = cfg
        if cfg.torch_threads > 0 and torch.get_num_threads() != cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        self.rng = np.random.default_rng(cfg.seed)
        gen = torch.Generator().manual_seed(cfg.seed)
        with torch.random.fork_rng(devices=[]):  # the network's init from cfg.seed alone, torch's global rng untouched
            torch.manual_seed(int(torch.randint(0, 2**31 - 1, (1,), generator=gen)))
            self.q = self.make_network()
        self.q_target = copy.deepcopy(self.q)
        warm_kernels()  # loaded (or compiled) now, not on the first tick
        self._opt: torch.optim.Adam | None = None
        self.replay = ReplayBuffer(cfg.buffer_size, cfg.obs_dim, reward_dim=reward_dim)
        self.train_mode = False
        self.env_steps = 0
        self.grad_steps = 0
        self.resumed = False  # loaded from a trained checkpoint: learning starts after one batch
        self._since_update = 0
        self.last_metrics: dict[str, float] = {}

    @abstractmethod
    def make_network(self) -> nn.Module:
        """The Q-network of this learner (its output layout is the subclass's)."""

    @property
    def opt(self) -> torch.optim.Adam:
        """Built on the first update: an evaluating agent never needs it, and the first optimizer a
        process builds imports torch's compiler stack (~2 s), which would land inside an episode."""
        if self._opt is None:
            self._opt = torch.optim.Adam(self.q.parameters(), lr=self.cfg.lr)
        return self._opt

    @property
    def epsilon(self) -> float:
        c = self.cfg
        return (
            linear_schedule(self.env_steps, c.eps_start, c.eps_end, c.eps_decay_steps)
            if self.train_mode
            else c.eps_eval
        )

    def epsilon_greedy(self, scores: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
        """(n,) int64: argmax of ``scores`` (n, n_actions) over the allowed actions of ``mask`` (n, n_actions)
        bool, each row replaced with probability ε by a uniform draw among its allowed actions."""
        if mask is None:
            greedy = scores.argmax(axis=1)
        else:  # np.where(mask, scores, −inf).argmax(axis=1) in one compiled pass
            greedy = np.empty(len(scores), dtype=np.int64)
            masked_argmax(scores, mask, greedy)
        eps = self.epsilon
        if eps <= 0:
            return greedy
        explore = self.rng.random(len(scores)) < eps
        if mask is None:
            rand = self.rng.integers(0, self.cfg.n_actions, size=len(scores))
        else:  # uniform over the allowed actions of each row
            rand = (self.rng.random(mask.shape) * mask).argmax(axis=1)
        return np.where(explore, rand, greedy)

    def observe(self, s, a, r, s2, terminated) -> dict[str, float]:
        """Store n transitions (train mode only); run the gradient steps due. Returns the last update's metrics."""
        if len(a) == 0 or not self.train_mode:
            return {}
        self.replay.add(s, a, r, s2, terminated)
        self.env_steps += len(a)
        self._since_update += len(a)
        metrics: dict[str, float] = {}
        starts = self.cfg.batch_size if self.resumed else max(self.cfg.learning_starts, self.cfg.batch_size)
        if self.replay.size >= starts:
            while self._since_update >= self.cfg.train_frequency:
                self._since_update -= self.cfg.train_frequency
                metrics = self.update()
        else:
            self._since_update = 0
        return metrics

    @abstractmethod
    def update(self) -> dict[str, float]:
        """One gradient step on a replay batch with the subclass's target; its metrics."""

    def apply(self, loss: torch.Tensor) -> float:
        """Backpropagate ``loss``, clip the gradient norm, step Adam; hard target copy when due. The norm."""
        self.opt.zero_grad()
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.q.parameters(), self.cfg.max_grad_norm)
        self.opt.step()
        self.grad_steps += 1
        if self.grad_steps % self.cfg.target_update_interval == 0:
            self.q_target.load_state_dict(self.q.state_dict())
        return float(grad_norm)
