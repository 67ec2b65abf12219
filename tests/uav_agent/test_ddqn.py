"""The DDQN update rule: exact Double-DQN target arithmetic, terminated-only masking, convergence on a tiny MDP."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from skylane.uav_agent.ddqn import DdqnConfig, DdqnLearner, DdqnPool, ReplayBuffer, linear_epsilon


def linear_learner(double: bool, **kw) -> DdqnLearner:
    cfg = DdqnConfig(obs_dim=2, n_actions=2, hidden=(), gamma=0.5, double=double, **kw)
    return DdqnLearner(cfg)


def set_linear(net: torch.nn.Module, weight, bias=(0.0, 0.0)) -> None:
    lin = net.net[0]
    with torch.no_grad():
        lin.weight.copy_(torch.tensor(weight, dtype=torch.float32))
        lin.bias.copy_(torch.tensor(bias, dtype=torch.float32))


def test_double_target_uses_online_argmax_and_target_value():
    # s' = (1, 2). Online Q(s') = (1, 2) → a* = 1. Target Q(s') = (3, 2): Double values a* = 1 at 2,
    # plain DQN takes the target max 3. y = r + γ·v with r = 1, γ = 0.5.
    s2 = torch.tensor([[1.0, 2.0]])
    r = torch.tensor([1.0])
    for double, want in ((True, 1.0 + 0.5 * 2.0), (False, 1.0 + 0.5 * 3.0)):
        ln = linear_learner(double)
        set_linear(ln.q, [[1.0, 0.0], [0.0, 1.0]])
        set_linear(ln.q_target, [[3.0, 0.0], [0.0, 1.0]])
        assert ln.td_target(r, s2, torch.tensor([0.0])).item() == pytest.approx(want)
        # terminated: no bootstrap at all
        assert ln.td_target(r, s2, torch.tensor([1.0])).item() == pytest.approx(1.0)


def test_value_clip_bounds_the_bootstrap_by_the_stored_rewards():
    # Stored rewards in [−1, 3], γ = 0.5: every discounted return lies in [−2, 6]. A target network that
    # values s' at 100 (a run-away) is clipped to 6 with value_clip, used as is without.
    s2 = torch.tensor([[1.0, 2.0]])
    r = torch.tensor([1.0])
    obs = np.zeros((2, 2), np.float32)
    for clip, want in ((True, 1.0 + 0.5 * 6.0), (False, 1.0 + 0.5 * 100.0)):
        ln = linear_learner(True, value_clip=clip, learning_starts=10**6)
        ln.train_mode = True
        assert ln.value_bounds() == (-np.inf, np.inf)  # nothing stored yet: no bound
        ln.observe(obs, np.array([0, 1]), np.array([-1.0, 3.0], np.float32), obs, np.zeros(2, np.float32))
        # the range is tracked only when the clip is on (no per-tick reductions otherwise)
        assert ln.value_bounds() == ((-2.0, 6.0) if clip else (-np.inf, np.inf))
        set_linear(ln.q, [[0.0, 0.0], [0.0, 1.0]])
        set_linear(ln.q_target, [[0.0, 0.0], [0.0, 50.0]])  # Q_target(s', a* = 1) = 100
        assert ln.td_target(r, s2, torch.tensor([0.0])).item() == pytest.approx(want)
    # a value inside the range is untouched: the clip changes nothing while the values are sane
    ln = linear_learner(True, value_clip=True, learning_starts=10**6)
    ln.train_mode = True
    ln.observe(obs, np.array([0, 1]), np.array([-1.0, 3.0], np.float32), obs, np.zeros(2, np.float32))
    set_linear(ln.q, [[0.0, 0.0], [0.0, 1.0]])
    set_linear(ln.q_target, [[0.0, 0.0], [0.0, 1.0]])  # Q_target(s', 1) = 2
    assert ln.td_target(r, s2, torch.tensor([0.0])).item() == pytest.approx(1.0 + 0.5 * 2.0)


def test_update_step_moves_q_toward_target_with_huber_gradient():
    ln = linear_learner(True, lr=0.1, batch_size=1, learning_starts=1, buffer_size=1, max_grad_norm=1e9)
    set_linear(ln.q, [[0.0, 0.0], [0.0, 0.0]])
    set_linear(ln.q_target, [[0.0, 0.0], [0.0, 0.0]])
    s = np.array([[1.0, 0.0]], np.float32)
    ln.replay.add(s, np.array([0]), np.array([5.0], np.float32), s, np.array([1.0], np.float32))
    m = ln.update()
    # Huber with δ = 1 and error 5: loss = 5 − 0.5 = 4.5; the gradient is clipped to magnitude 1 per unit.
    assert m["losses/td_loss"] == pytest.approx(4.5)
    q = ln.q_values(s)[0]
    assert q[0] > 0 and q[1] == pytest.approx(0.0)


def test_converges_to_known_q_star_on_a_two_state_chain():
    # s0: a0 → r=1, terminal; a1 → r=0 → s1.   s1: a0 → r=2, terminal; a1 → r=0 → s0.   γ = 0.9
    # Q*(s1,a0)=2, Q*(s0,a1)=1.8, Q*(s0,a0)=1, Q*(s1,a1)=0.9·1.8=1.62.
    cfg = DdqnConfig(
        obs_dim=2,
        n_actions=2,
        hidden=(),
        lr=0.05,
        gamma=0.9,
        batch_size=16,
        buffer_size=512,
        learning_starts=16,
        train_frequency=1,
        target_update_interval=20,
        seed=3,
    )
    ln = DdqnLearner(cfg)
    ln.train_mode = True
    eye = np.eye(2, dtype=np.float32)
    nxt = {(0, 0): (1.0, 0, 1.0), (0, 1): (0.0, 1, 0.0), (1, 0): (2.0, 1, 1.0), (1, 1): (0.0, 0, 0.0)}
    rng = np.random.default_rng(0)
    for _ in range(1500):
        s, a = int(rng.integers(2)), int(rng.integers(2))
        r, s2, term = nxt[(s, a)]
        ln.observe(eye[[s]], np.array([a]), np.array([r], np.float32), eye[[s2]], np.array([term], np.float32))
    q = ln.q_values(eye)
    np.testing.assert_allclose(q, [[1.0, 1.8], [2.0, 1.62]], atol=0.05)
    ln.train_mode = False
    assert ln.act(eye).tolist() == [1, 0]


def test_epsilon_schedule_and_masked_exploration():
    cfg = DdqnConfig(obs_dim=2, n_actions=3, eps_start=1.0, eps_end=0.1, eps_decay_steps=100)
    assert linear_epsilon(0, cfg) == 1.0 and linear_epsilon(50, cfg) == pytest.approx(0.55)
    assert linear_epsilon(10_000, cfg) == pytest.approx(0.1)
    ln = DdqnLearner(cfg)
    ln.train_mode = True  # ε = 1: every action random, but only allowed ones
    mask = np.array([[True, False, True]] * 200)
    acts = ln.act(np.zeros((200, 2), np.float32), mask)
    assert set(acts.tolist()) == {0, 2}
    ln.train_mode = False  # eval: greedy, ε = 0
    assert ln.epsilon == 0.0


def test_replay_ring_and_sampling_deterministic():
    buf = ReplayBuffer(capacity=4, obs_dim=1)
    for i in range(6):
        buf.add(np.array([[i]], np.float32), np.array([i]), np.array([i], np.float32), np.array([[i]]), np.array([0.0]))
    assert buf.size == 4 and sorted(buf.actions.tolist()) == [2, 3, 4, 5]
    a = buf.sample(8, np.random.default_rng(1))[1]
    b = buf.sample(8, np.random.default_rng(1))[1]
    assert a.tolist() == b.tolist()


def test_checkpoint_roundtrip_weights_only_and_per_uav_from_shared(tmp_path):
    cfg = DdqnConfig(obs_dim=5, n_actions=4, hidden=(8,), seed=2)
    pool = DdqnPool(cfg, shared=True)
    x = np.random.default_rng(0).normal(size=(3, 5)).astype(np.float32)
    q = pool.learner(0).q_values(x)
    path = pool.save(tmp_path / "c.pt", meta={"episodes": 1})
    blob = torch.load(path, weights_only=True)  # plain dicts and tensors only
    assert blob["config"]["obs_dim"] == 5
    again = DdqnPool.load(path)
    np.testing.assert_allclose(again.learner(7).q_values(x), q)
    per = DdqnPool.load(path, shared=False)
    np.testing.assert_allclose(per.learner(3).q_values(x), q)
    assert per.learner(3) is not per.learner(4)


def test_seeded_init_is_deterministic_and_independent_of_global_rng():
    cfg = DdqnConfig(obs_dim=4, n_actions=3, seed=11)
    x = np.ones((1, 4), np.float32)
    torch.manual_seed(0)
    a = DdqnLearner(cfg).q_values(x)
    torch.manual_seed(999)
    b = DdqnLearner(cfg).q_values(x)
    np.testing.assert_array_equal(a, b)


def test_numpy_action_values_follow_the_network_through_updates_and_loads(tmp_path):
    """Acting reads the parameters through numpy views: equal to torch's forward before and after
    optimizer steps, and after loading a checkpoint into the learner."""
    cfg = DdqnConfig(obs_dim=6, n_actions=4, hidden=(16, 8), learning_starts=0, batch_size=8, seed=3)
    ln = DdqnLearner(cfg)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(32, 6)).astype(np.float32)
    np.testing.assert_allclose(ln.q_values(x), ln.q_values_torch(x), rtol=1e-5, atol=1e-6)
    ln.replay.add(x, rng.integers(0, 4, 32), rng.normal(size=32).astype(np.float32), x, np.zeros(32, np.float32))
    before = ln.q_values(x).copy()
    for _ in range(5):
        ln.update()
    after = ln.q_values(x)
    assert not np.allclose(before, after)  # the views saw the in-place optimizer steps
    np.testing.assert_allclose(after, ln.q_values_torch(x), rtol=1e-5, atol=1e-6)
    other = DdqnLearner(DdqnConfig(obs_dim=6, n_actions=4, hidden=(16, 8), seed=9))
    other.q_values(x)  # build its cache, then overwrite its parameters
    other.q.load_state_dict(ln.q.state_dict())
    np.testing.assert_allclose(other.q_values(x), after, rtol=1e-5, atol=1e-6)


def _numpy_forward(ln: DdqnLearner, states: np.ndarray) -> np.ndarray:
    """The all-numpy acting forward (matmul, ``x += b``, ``np.maximum``) the compiled bias pass replaces."""
    layers = ln._numpy_layers()
    x = np.asarray(states, dtype=np.float32)
    for i, (w_t, b) in enumerate(layers):
        x = x @ w_t
        x += b
        if i < len(layers) - 1:
            np.maximum(x, 0.0, out=x)
    return x


def test_acting_forward_is_bit_identical_to_the_numpy_forward():
    from skylane.uav_agent.selection import DEFAULT_CHECKPOINT

    ln = DdqnPool.load(DEFAULT_CHECKPOINT).learner(0)
    rng = np.random.default_rng(5)
    for n in (1, 5, 30, 33, 100):
        x = rng.normal(0.3, 1.0, size=(n, ln.cfg.obs_dim)).astype(np.float32)
        x[0, :4] = 0.0
        np.testing.assert_array_equal(ln.q_values(x), _numpy_forward(ln, x))
    x = np.zeros((3, ln.cfg.obs_dim), np.float32)
    x[1, 2] = np.nan
    got, want = ln.q_values(x), _numpy_forward(ln, x)
    np.testing.assert_array_equal(got, want)
    assert np.isnan(got[1]).all()


def test_bias_relu_kernel_is_numpys_add_and_maximum_bit_for_bit():
    from skylane.uav_agent.qnet_kernel import bias_relu

    x = np.array([[-0.0, 0.0, np.nan, -1.5, 2.0, -np.inf, np.inf, 1e-45]], np.float32)
    b = np.array([-0.0, -0.0, 1.0, 1.5, -2.0, 1.0, -1.0, -1e-45], np.float32)
    for relu in (True, False):
        want = x + b
        if relu:
            np.maximum(want, 0.0, out=want)
        got = x.copy()
        bias_relu(got, b, relu)
        np.testing.assert_array_equal(got.view(np.int32), want.view(np.int32))  # signs of zero and NaNs too


def test_masked_greedy_choice_is_numpys_where_argmax():
    ln = DdqnLearner(DdqnConfig(obs_dim=2, n_actions=6))
    rng = np.random.default_rng(1)
    q = rng.integers(-2, 3, size=(400, 6)).astype(np.float32)  # many ties
    q[rng.random(q.shape) < 0.05] = np.nan
    q[rng.random(q.shape) < 0.05] = -np.inf
    mask = rng.random(q.shape) < 0.6
    mask[:5] = False  # nothing allowed: action 0, as argmax over all −inf
    want = np.where(mask, q, -np.inf).argmax(axis=1)
    np.testing.assert_array_equal(ln.epsilon_greedy(q, mask), want)
    np.testing.assert_array_equal(ln.epsilon_greedy(q, None), q.argmax(axis=1))
