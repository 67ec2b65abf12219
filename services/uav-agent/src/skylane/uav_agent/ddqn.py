"""Double DQN for the UAV tele action (the paper's a_tele = argmax_a Q(o, a_mot, a; θ)), in torch.

Read top to bottom like CleanRL's ``dqn.py`` — config, network, ε schedule, replay, update — but
importable: :class:`DdqnLearner` is one network with its target, optimizer and replay buffer;
:class:`DdqnPool` holds one learner shared by all UAVs of a host, or one per UAV.

The update (``td_target`` then ``update``):

    a*  = argmax_a Q_online(s', a)                      (online network picks; plain DQN: target picks)
    y   = r + γ · (1 − terminated) · Q_target(s', a*)   (bootstrap masked by `terminated` only;
                                                         a truncated episode still bootstraps)
    L   = Huber_δ(Q_online(s, a) − y), gradient-norm clipped, Adam
    every target_update_interval gradient steps: θ_target ← θ_online (hard copy)

Checkpoints are ``torch.save`` of plain dicts (config + state_dicts) and load with ``weights_only=True``.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from torch import nn

from skylane.schemas import RewardConfig

CHECKPOINT_FORMAT = 1


@dataclass
class DdqnConfig:
    obs_dim: int
    """Length of the state feature vector (skylane.uav_agent.features.tele_state_dim(B))."""
    n_actions: int
    """2 + B: stay, HO to each BS, request HAPS."""
    hidden: tuple[int, ...] = (128, 128)
    """Hidden layer widths of the Q-network MLP (ReLU)."""
    lr: float = 5e-4
    """Adam learning rate."""
    gamma: float = 0.8
    """Discount per tick (0.05 s); 0.8 gives an effective horizon of ~5 ticks."""
    batch_size: int = 64
    """Transitions per gradient step."""
    buffer_size: int = 50_000
    """Uniform replay capacity (transitions, ring buffer)."""
    learning_starts: int = 1_000
    """Transitions stored before the first gradient step."""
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
    huber_delta: float = 1.0
    """Huber loss δ (smooth L1 beta)."""
    max_grad_norm: float = 10.0
    """Gradient-norm clip."""
    double: bool = True
    """Double DQN target (online argmax, target evaluates); False = plain DQN max over the target."""
    reward_weights: tuple[float, float, float, float] = RewardConfig.model_fields["tele_weights"].default
    """w·R scalarising [R_tran, R_tele, −C_safe, −C_HO] for this learner, stored in its checkpoint; the default
    is the scenario's ``rewards.tele_weights`` (its owner: meaning and units there)."""
    seed: int = 0
    """Seeds network init, ε draws and replay sampling."""
    torch_threads: int = 1
    """torch intra-op threads (process-wide). For this tiny MLP more threads only spin (``bench/ddqn.py``
    compares one and two threads; docs/benchmarks.md)."""

    def to_dict(self) -> dict:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        d["reward_weights"] = list(self.reward_weights)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> DdqnConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown DdqnConfig fields in checkpoint: {sorted(unknown)}")
        d = dict(d)
        d["hidden"] = tuple(d.get("hidden", (128, 128)))
        if "reward_weights" in d:
            d["reward_weights"] = tuple(d["reward_weights"])
        return cls(**d)


class QNetwork(nn.Module):
    """MLP: (batch, obs_dim) → (batch, n_actions) action values."""

    def __init__(self, obs_dim: int, n_actions: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = obs_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, n_actions))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def linear_epsilon(step: int, cfg: DdqnConfig) -> float:
    """ε after ``step`` transitions: linear from eps_start to eps_end over eps_decay_steps, then flat."""
    frac = min(step / max(cfg.eps_decay_steps, 1), 1.0)
    return cfg.eps_start + frac * (cfg.eps_end - cfg.eps_start)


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


class DdqnLearner:
    """One Q-network + target network + Adam + replay. ``train_mode`` switches ε and learning."""

    def __init__(self, cfg: DdqnConfig) -> None:
        self.cfg = cfg
        if cfg.torch_threads > 0 and torch.get_num_threads() != cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        self.rng = np.random.default_rng(cfg.seed)
        gen = torch.Generator().manual_seed(cfg.seed)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(torch.randint(0, 2**31 - 1, (1,), generator=gen)))
            self.q = QNetwork(cfg.obs_dim, cfg.n_actions, cfg.hidden)
        self.q_target = copy.deepcopy(self.q)
        self._np_key: tuple = ()
        self._linears: list[nn.Linear] = []
        self._np_layers: list[tuple[np.ndarray, np.ndarray]] = []
        self._opt: torch.optim.Adam | None = None
        self.replay = ReplayBuffer(cfg.buffer_size, cfg.obs_dim)
        self.train_mode = False
        self.env_steps = 0
        self.grad_steps = 0
        self.resumed = False  # loaded from a trained checkpoint: learning starts after one batch (load_state)
        self._since_update = 0
        self.reward_sum = 0.0
        self.last_metrics: dict[str, float] = {}

    @property
    def opt(self) -> torch.optim.Adam:
        """Built on the first update: an evaluating agent never needs it, and the first optimizer a
        process builds imports torch's compiler stack (~2 s), which would land inside an episode."""
        if self._opt is None:
            self._opt = torch.optim.Adam(self.q.parameters(), lr=self.cfg.lr)
        return self._opt

    # action selection -----------------------------------------------------------------------------
    @property
    def epsilon(self) -> float:
        return linear_epsilon(self.env_steps, self.cfg) if self.train_mode else self.cfg.eps_eval

    def q_values(self, states: np.ndarray) -> np.ndarray:
        """(n, obs_dim) → (n, n_actions) online action values.

        Acting runs the MLP in numpy on copies of the online network's parameters: for 30 rows torch's
        per-op dispatch outweighs the three small matmuls (``bench/ddqn.py`` compares the two). The weights
        are copied transposed and contiguous (x @ Wᵀ on torch's (out, in) layout as a view was slower in
        OpenBLAS), and
        copied again whenever a parameter changes: torch bumps a tensor's version on every in-place update
        (optimizer steps, ``load_state_dict``), and its storage moves when it is replaced."""
        layers = self._numpy_layers()
        x = np.asarray(states, dtype=np.float32)
        last = len(layers) - 1
        for i, (w_t, b) in enumerate(layers):
            x = x @ w_t
            x += b
            if i < last:
                np.maximum(x, 0.0, out=x)
        return x

    def q_values_torch(self, states: np.ndarray) -> np.ndarray:
        """The same action values through torch (the reference ``q_values`` is checked against)."""
        with torch.no_grad():
            return self.q(torch.as_tensor(states, dtype=torch.float32)).numpy()

    def _numpy_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        if not self._linears:
            self._linears = [m for m in self.q.net if isinstance(m, nn.Linear)]
        params = [(m._parameters["weight"], m._parameters["bias"]) for m in self._linears]
        key = tuple((p.data_ptr(), p._version) for pair in params for p in pair)
        if self._np_key != key:
            self._np_layers = [
                (np.ascontiguousarray(w.detach().numpy().T), b.detach().numpy().copy()) for w, b in params
            ]
            self._np_key = key
        return self._np_layers

    def act(self, states: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """ε-greedy actions (n,) int64 for states (n, obs_dim); mask (n, n_actions) bool of allowed actions."""
        q = self.q_values(states)
        if mask is not None:
            q = np.where(mask, q, -np.inf)
        greedy = q.argmax(axis=1)
        eps = self.epsilon
        if eps <= 0:
            return greedy
        explore = self.rng.random(len(states)) < eps
        if mask is None:
            rand = self.rng.integers(0, self.cfg.n_actions, size=len(states))
        else:  # uniform over the allowed actions of each row
            u = self.rng.random(mask.shape) * mask
            rand = u.argmax(axis=1)
        return np.where(explore, rand, greedy)

    # learning ---------------------------------------------------------------------------------------
    def td_target(self, rewards: torch.Tensor, next_obs: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
        """y = r + γ(1 − terminated)·Q_target(s', a*) with a* from the online net (Double) or the target (plain)."""
        with torch.no_grad():
            q_next_target = self.q_target(next_obs)
            if self.cfg.double:
                a_star = self.q(next_obs).argmax(dim=1, keepdim=True)
            else:
                a_star = q_next_target.argmax(dim=1, keepdim=True)
            v_next = q_next_target.gather(1, a_star).squeeze(1)
            return rewards + self.cfg.gamma * (1.0 - terminated) * v_next

    def observe(
        self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s2: np.ndarray, terminated: np.ndarray
    ) -> dict[str, float]:
        """Store n transitions; in train mode run the gradient steps due. Returns the last update's metrics."""
        if len(a) == 0 or not self.train_mode:
            return {}
        self.replay.add(s, a, r, s2, terminated)
        self.reward_sum += float(np.sum(r))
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

    def update(self) -> dict[str, float]:
        """One gradient step on a uniform minibatch; hard target copy when due."""
        s, a, r, s2, term = (torch.as_tensor(x) for x in self.replay.sample(self.cfg.batch_size, self.rng))
        y = self.td_target(r, s2, term)
        q_sa = self.q(s).gather(1, a.unsqueeze(1)).squeeze(1)
        loss = nn.functional.smooth_l1_loss(q_sa, y, beta=self.cfg.huber_delta)
        self.opt.zero_grad()
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.q.parameters(), self.cfg.max_grad_norm)
        self.opt.step()
        self.grad_steps += 1
        if self.grad_steps % self.cfg.target_update_interval == 0:
            self.q_target.load_state_dict(self.q.state_dict())
        self.last_metrics = {
            "losses/td_loss": loss.item(),
            "losses/q_values": q_sa.mean().item(),
            "losses/grad_norm": float(grad_norm),
            "charts/epsilon": self.epsilon,
        }
        return self.last_metrics

    # persistence ------------------------------------------------------------------------------------
    def state(self) -> dict:
        return {
            "q": self.q.state_dict(),
            "q_target": self.q_target.state_dict(),
            "env_steps": self.env_steps,
            "grad_steps": self.grad_steps,
        }

    def load_state(self, state: dict) -> None:
        """Weights and the schedule position: a loaded learner in train mode continues its ε schedule where
        the checkpoint left it, and (having trained) starts learning once it holds one batch, not after
        learning_starts (which protects a fresh network). A checkpoint saved before the counters were stored
        counts as trained to the end of its ε schedule."""
        self.q.load_state_dict(state["q"])
        self.q_target.load_state_dict(state.get("q_target", state["q"]))
        self.env_steps = int(state.get("env_steps", self.cfg.eps_decay_steps))
        self.grad_steps = int(state.get("grad_steps", 0))
        self.resumed = "env_steps" not in state or self.grad_steps > 0


class DdqnPool:
    """The DDQN(s) of one host: one learner for all UAVs (``shared``) or one per UAV id."""

    def __init__(self, cfg: DdqnConfig, shared: bool = True) -> None:
        self.cfg, self.shared = cfg, shared
        self._learners: dict[int, DdqnLearner] = {}
        self._template: dict | None = None
        self._train = False

    def learner(self, uav_id: int) -> DdqnLearner:
        key = -1 if self.shared else uav_id
        if key not in self._learners:
            seed = self.cfg.seed if self.shared else self.cfg.seed + 1 + uav_id
            ln = DdqnLearner(DdqnConfig.from_dict({**self.cfg.to_dict(), "seed": seed}))
            if self._template:
                t = self._template
                ln.load_state(t.get(key) or t.get(-1) or next(iter(t.values())))
            ln.train_mode = self._train
            self._learners[key] = ln
        return self._learners[key]

    def groups(self, uav_ids: list[int]) -> list[tuple[DdqnLearner, np.ndarray]]:
        """(learner, row indices into uav_ids) for every learner the given UAVs use."""
        if self.shared:
            return [(self.learner(uav_ids[0]), np.arange(len(uav_ids)))] if uav_ids else []
        return [(self.learner(u), np.array([i])) for i, u in enumerate(uav_ids)]

    def set_train(self, train: bool) -> None:
        self._train = train
        for ln in self._learners.values():
            ln.train_mode = train

    @property
    def learners(self) -> dict[int, DdqnLearner]:
        return self._learners

    def save(self, path: str | Path, meta: dict | None = None) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        states = {int(k): ln.state() for k, ln in self._learners.items()}
        if not states and self._template is not None:
            states = self._template
        torch.save(
            {
                "format": CHECKPOINT_FORMAT,
                "config": self.cfg.to_dict(),
                "shared": self.shared,
                "states": states,
                "meta": meta or {},
            },
            path,
        )
        return path

    @classmethod
    def load(cls, path: str | Path, shared: bool | None = None, seed: int | None = None) -> DdqnPool:
        """Load a checkpoint (weights_only). A shared checkpoint can seed per-UAV learners (each starts from it)."""
        blob = torch.load(Path(path), weights_only=True, map_location="cpu")
        if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: not a Skylane DDQN checkpoint (format {CHECKPOINT_FORMAT})")
        cfg = DdqnConfig.from_dict(blob["config"])
        if seed is not None:
            cfg.seed = seed
        pool = cls(cfg, shared=blob["shared"] if shared is None else shared)
        pool._template = {int(k): v for k, v in blob["states"].items()}
        pool.meta = blob.get("meta", {})
        return pool
