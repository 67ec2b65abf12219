"""Double DQN for the UAV tele action (the paper's a_tele = argmax_a Q(o, a_mot, a; θ)), in torch.

Read top to bottom like CleanRL's ``dqn.py`` — config, network, update — but importable: :class:`DdqnLearner`
is one network with its target, optimizer and replay buffer (the set-up, ε schedule, replay and ε-greedy
choice it shares with the Envelope learner are :mod:`.qlearner`'s); :class:`DdqnPool` holds one learner
shared by all UAVs of a host, or one per UAV.

The update (``td_target`` then ``update``):

    a*  = argmax_a Q_online(s', a)                      (online network picks; plain DQN: target picks)
    y   = r + γ · (1 − terminated) · Q_target(s', a*)   (bootstrap masked by `terminated` only;
                                                         a truncated episode still bootstraps)
    L   = Huber_δ(Q_online(s, a) − y), gradient-norm clipped, Adam
    every target_update_interval gradient steps: θ_target ← θ_online (hard copy)

Checkpoints are ``torch.save`` of plain dicts (config + state_dicts) and load with ``weights_only=True``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from skylane.schemas import RewardConfig

from .qlearner import QLearner, QLearnerConfig, ReplayBuffer, linear_schedule, mlp
from .qnet_kernel import bias_relu

__all__ = ["DdqnConfig", "DdqnLearner", "DdqnPool", "QNetwork", "ReplayBuffer", "linear_epsilon"]

CHECKPOINT_FORMAT = 1


@dataclass
class DdqnConfig(QLearnerConfig):
    """The Double DQN's configuration: :class:`~.qlearner.QLearnerConfig`'s fields (defaults: the tele DDQN's,
    a step = a tick of 0.05 s; the two redeclared below differ from the shared defaults) and its own fields."""

    buffer_size: int = 200_000
    """Uniform replay capacity (transitions). The tele DDQN stores M transitions a tick (10 000 per 50 s at
    M = 10): 200k keeps ~20 episodes of 60 s, so the rare handover actions of the exploring episodes stay in
    the batches. With 50k (the shared default, ~5 episodes) the values of rarely taken actions drifted up
    once those were gone, and the greedy policy handed over in bursts (docs/agents.md, "the tele DDQN")."""
    target_update_interval: int = 2_000
    """Gradient steps between hard target copies. The tele DDQN makes M/train_frequency gradient steps a tick
    (2.5 at M = 10): 2 000 is a copy every ~40 s of flight (250 was every 5 s, and an overestimated action
    fed its own target within seconds: Q ran away to twice its scale in the diagnostic runs)."""

    huber_delta: float = 1.0
    """Huber loss δ (smooth L1 beta)."""
    double: bool = True
    """Double DQN target (online argmax, target evaluates); False = plain DQN max over the target."""
    value_clip: bool = True
    """Clip the bootstrapped value Q_target(s', a*) to [min(r_lo, 0), max(r_hi, 0)] / (1 − γ), r_lo / r_hi the
    smallest / largest reward this learner has stored (since it was made or loaded): the range every
    discounted return of such rewards lies in, so the clip never binds while the values are sane and cuts a
    run-away's feedback through the target. On for the tele DDQN: its shipped checkpoint's run first differs
    with it in episode 119, after the 73 it was trained for, so the record's command still reproduces it;
    ddqn-joint's configuration turns it off (the one its checkpoint was trained with). docs/agents.md, "A cap
    on the bootstrapped value", has the run-away it prevents."""
    reward_weights: tuple[float, float, float, float] = RewardConfig.model_fields["tele_weights"].default
    """w·R scalarising [R_tran, R_tele, −C_safe, −C_HO] for this learner, stored in its checkpoint; the default
    is the scenario's ``rewards.tele_weights`` (its owner: meaning and units there)."""


class QNetwork(nn.Module):
    """MLP: (batch, obs_dim) → (batch, n_actions) action values."""

    def __init__(self, obs_dim: int, n_actions: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, hidden, n_actions)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def linear_epsilon(step: int, cfg: QLearnerConfig) -> float:
    """ε after ``step`` transitions: linear from eps_start to eps_end over eps_decay_steps, then flat."""
    return linear_schedule(step, cfg.eps_start, cfg.eps_end, cfg.eps_decay_steps)


class DdqnLearner(QLearner):
    """One Q-network + target network + Adam + replay. ``train_mode`` switches ε and learning."""

    cfg: DdqnConfig

    def __init__(self, cfg: DdqnConfig) -> None:
        super().__init__(cfg)
        self._np_key: list = []
        self._params: list[torch.Tensor] = []
        self._np_layers: list[tuple[np.ndarray, np.ndarray]] = []
        self.reward_sum = 0.0
        self.reward_range = (np.inf, -np.inf)  # (smallest, largest) reward stored: value_clip's bounds
        # a load with assign=True replaces the Parameter objects: list them again on the next forward
        self.q.register_load_state_dict_post_hook(self._forget_params)

    def make_network(self) -> nn.Module:
        return QNetwork(self.cfg.obs_dim, self.cfg.n_actions, self.cfg.hidden)

    # action selection -----------------------------------------------------------------------------
    def q_values(self, states: np.ndarray) -> np.ndarray:
        """(n, obs_dim) → (n, n_actions) online action values.

        Acting runs the MLP in numpy on copies of the online network's parameters: for 30 rows torch's
        per-op dispatch outweighs the three small matmuls (``bench/ddqn.py`` compares the two). The weights
        are copied transposed and contiguous (x @ Wᵀ on torch's (out, in) layout as a view was slower in
        OpenBLAS), and copied again whenever a parameter changes: torch bumps a tensor's version on every
        in-place update (optimizer steps, ``load_state_dict``), and its storage moves when it is replaced.
        Each layer is one numpy matmul and one compiled bias(+ReLU) pass in place (:mod:`.qnet_kernel`: the
        same float32 arithmetic as ``x += b; np.maximum(x, 0, out=x)``)."""
        layers = self._numpy_layers()
        x = np.asarray(states, dtype=np.float32)
        last = len(layers) - 1
        for i, (w_t, b) in enumerate(layers):
            x = x @ w_t
            bias_relu(x, b, i < last)
        return x

    def q_values_torch(self, states: np.ndarray) -> np.ndarray:
        """The same action values through torch (the reference ``q_values`` is checked against)."""
        with torch.no_grad():
            return self.q(torch.as_tensor(states, dtype=torch.float32)).numpy()

    def _forget_params(self, *_) -> None:
        self._params = []

    def _numpy_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        if not self._params:
            linears = [m for m in self.q.net if isinstance(m, nn.Linear)]
            self._params = [p for m in linears for p in (m._parameters["weight"], m._parameters["bias"])]
        key = [(p.data_ptr(), p._version) for p in self._params]
        if self._np_key != key:
            ps = self._params
            self._np_layers = [
                (np.ascontiguousarray(w.detach().numpy().T), b.detach().numpy().copy())
                for w, b in zip(ps[0::2], ps[1::2], strict=True)
            ]
            self._np_key = key
        return self._np_layers

    def act(self, states: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """ε-greedy actions (n,) int64 for states (n, obs_dim); mask (n, n_actions) bool of allowed actions."""
        return self.epsilon_greedy(self.q_values(states), mask)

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
            if self.cfg.value_clip:
                lo, hi = self.value_bounds()
                v_next = v_next.clamp(lo, hi)
            return rewards + self.cfg.gamma * (1.0 - terminated) * v_next

    def value_bounds(self) -> tuple[float, float]:
        """[min(r_lo, 0), max(r_hi, 0)] / (1 − γ) over the rewards stored so far (value_clip's range)."""
        lo, hi = self.reward_range
        if self.cfg.gamma >= 1.0 or lo > hi:  # undiscounted, or nothing stored yet: no bound
            return -np.inf, np.inf
        scale = 1.0 / (1.0 - self.cfg.gamma)
        return min(lo, 0.0) * scale, max(hi, 0.0) * scale

    def observe(
        self, s: np.ndarray, a: np.ndarray, r: np.ndarray, s2: np.ndarray, terminated: np.ndarray
    ) -> dict[str, float]:
        """Store n transitions; in train mode run the gradient steps due. Returns the last update's metrics."""
        if len(a) and self.train_mode:
            self.reward_sum += float(np.sum(r))
            if self.cfg.value_clip:  # its bounds; no reductions on the training path otherwise
                lo, hi = self.reward_range
                self.reward_range = (min(lo, float(np.min(r))), max(hi, float(np.max(r))))
        return super().observe(s, a, r, s2, terminated)

    def update(self) -> dict[str, float]:
        """One gradient step on a uniform minibatch; hard target copy when due."""
        s, a, r, s2, term = (torch.as_tensor(x) for x in self.replay.sample(self.cfg.batch_size, self.rng))
        y = self.td_target(r, s2, term)
        q_sa = self.q(s).gather(1, a.unsqueeze(1)).squeeze(1)
        loss = nn.functional.smooth_l1_loss(q_sa, y, beta=self.cfg.huber_delta)
        grad_norm = self.apply(loss)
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
