"""Envelope Q-learning (envelope-morl): the envelope target against a hand computation, the homotopy loss,
convergence to the known Q* of a two-objective chain, preferences, and checkpoints. Real torch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from skylane.uav_agent.envelope import (
    EnvelopeConfig,
    EnvelopeLearner,
    check_preference,
    envelope_target,
    sample_preferences,
)


def test_envelope_target_matches_a_hand_computed_two_objective_case():
    """|W| = 2 candidate preferences, 2 actions, 2 objectives, two transitions with different own w.

    Q_online(s', a', w'_j):  j = 0: a0 = (2, 0), a1 = (0, 1);   j = 1: a0 = (0, 0), a1 = (3, 0.2)
    row 0, w = (0.5, 0.5): w·Q = j0: 1.0, 0.5; j1: 0.0, 1.6  → (j*, a*) = (1, 1)
    row 1, w = (0, 1):     w·Q = j0: 0.0, 1.0; j1: 0.0, 0.2  → (j*, a*) = (0, 1)
    The target network values the pick: Q_target(j1, a1) = (1, 4), Q_target(j0, a1) = (−1, 2); its other
    entries are large so that a pick by the target network (not the online one) would show.
    y = r + γ(1 − terminated)·Q_target(s', a*, w'_{j*}) with γ = 0.9."""
    q_on = torch.tensor([[[[2.0, 0.0], [0.0, 1.0]], [[0.0, 0.0], [3.0, 0.2]]]]).repeat(2, 1, 1, 1)
    q_tg = torch.tensor([[[[10.0, 10.0], [-1.0, 2.0]], [[10.0, 10.0], [1.0, 4.0]]]]).repeat(2, 1, 1, 1)
    w = torch.tensor([[0.5, 0.5], [0.0, 1.0]])
    r = torch.tensor([[0.5, -1.0], [0.0, 1.0]])
    y = envelope_target(q_on, q_tg, w, r, torch.zeros(2), 0.9)
    assert y[0].tolist() == pytest.approx([0.5 + 0.9 * 1.0, -1.0 + 0.9 * 4.0])
    assert y[1].tolist() == pytest.approx([0.0 + 0.9 * -1.0, 1.0 + 0.9 * 2.0])
    # terminated: no bootstrap
    y_t = envelope_target(q_on, q_tg, w, r, torch.tensor([1.0, 0.0]), 0.9)
    assert y_t[0].tolist() == pytest.approx([0.5, -1.0]) and y_t[1].tolist() == pytest.approx(y[1].tolist())
    # The envelope matters: with only row 0's own preference as candidate (j = 0 alone) the pick is a0 of j0.
    y_own = envelope_target(q_on[:, :1], q_tg[:, :1], w, r, torch.zeros(2), 0.9)
    assert y_own[0].tolist() == pytest.approx([0.5 + 0.9 * 10.0, -1.0 + 0.9 * 10.0])


def chain_learner(**kw) -> EnvelopeLearner:
    kw = {"homotopy_end": 0.5, **kw}
    cfg = EnvelopeConfig(
        obs_dim=2,
        n_actions=2,
        objectives=(0, 1),
        eval_preference=(0.5, 0.5),
        hidden=(32, 32),
        lr=3e-3,
        gamma=0.5,
        batch_size=32,
        learning_starts=32,
        target_update_interval=50,
        homotopy_steps=1,  # λ = homotopy_end at once: both terms (λ = 1 alone pins only w·Q, not the vector)
        seed=0,
        **kw,
    )
    ln = EnvelopeLearner(cfg)
    ln.train_mode = True
    return ln


S0, S1 = np.array([1.0, 0.0], np.float32), np.array([0.0, 1.0], np.float32)


def chain_transitions(n: int) -> tuple[np.ndarray, ...]:
    """s0 –a0→ r (1, 0), end;  s0 –a1→ r (0, 0), s1;  s1 –a0→ r (0, 0), end;  s1 –a1→ r (0, 2), end.

    Q*(s1, ·, w) = (0, 0), (0, 2) for every w with w2 > 0; Q*(s0, a0) = (1, 0), Q*(s0, a1) = γ·(0, 2) = (0, 1)."""
    s = np.array([S0, S0, S1, S1] * n)
    a = np.array([0, 1, 0, 1] * n)
    r = np.array([[1, 0], [0, 0], [0, 0], [0, 2]] * n, dtype=np.float32)
    s2 = np.array([S0, S1, S0, S0] * n)
    term = np.array([1, 0, 1, 1] * n, dtype=np.float32)
    return s, a, r, s2, term


def test_learner_converges_to_the_known_vector_q_of_a_two_objective_chain():
    ln = chain_learner()
    s, a, r, s2, term = chain_transitions(64)
    losses = []
    ln.observe(s[:32], a[:32], r[:32], s2[:32], term[:32])  # reaches learning_starts: the updates begin
    ln.replay.add(s, a, r, s2, term)
    for _ in range(1500):
        losses.append(ln.update()["losses/loss"])
    assert np.mean(losses[-50:]) < 0.1 * np.mean(losses[:50])  # the loss falls
    for w in ([0.8, 0.2], [0.5, 0.5], [0.2, 0.8]):
        q = ln.q_values(np.array([S0, S1]), np.array([w, w]))
        assert q[0, 0] == pytest.approx([1.0, 0.0], abs=0.1)
        assert q[0, 1] == pytest.approx([0.0, 1.0], abs=0.1)
        assert q[1, 1] == pytest.approx([0.0, 2.0], abs=0.15)
    ln.train_mode = False
    greedy = lambda w: ln.act(np.array([S0]), np.array([w], np.float32))[0]  # noqa: E731
    assert greedy([0.8, 0.2]) == 0 and greedy([0.2, 0.8]) == 1  # the preference picks the trade-off
    assert ln.act(np.array([S0]), np.array([[0.2, 0.8]], np.float32), np.array([[True, False]]))[0] == 0  # masked


def test_homotopy_and_epsilon_schedules_and_the_loss_mix():
    ln = chain_learner(homotopy_end=1.0)
    ln.cfg.homotopy_steps = 100
    assert ln.homotopy == 0.0 and ln.epsilon == 1.0
    s, a, r, s2, term = chain_transitions(8)
    ln.observe(s[:10], a[:10], r[:10], s2[:10], term[:10])
    assert ln.env_steps == 10 and ln.homotopy == pytest.approx(0.1)
    ln.observe(s, a, r, s2, term)  # past learning_starts: one gradient step per transition
    m = ln.last_metrics
    lam = m["charts/homotopy"]
    assert m["losses/loss"] == pytest.approx((1 - lam) * m["losses/vector_loss"] + lam * m["losses/scalarised_loss"])
    assert ln.grad_steps > 0
    ln.train_mode = False
    assert ln.epsilon == 0.0
    assert ln.observe(s, a, r, s2, term) == {}  # eval mode never learns


def test_preferences_are_checked_and_drawn_on_the_simplex():
    w = sample_preferences(500, 3, np.random.default_rng(0))
    assert w.shape == (500, 3) and np.allclose(w.sum(1), 1.0, atol=1e-6) and (w >= 0).all()
    assert abs(w[:, 0].mean() - 1 / 3) < 0.05
    with pytest.raises(ValueError, match="2 non-negative entries summing to 1"):
        check_preference((0.7, 0.7), 2)
    with pytest.raises(ValueError, match="eval_preference"):
        EnvelopeConfig(obs_dim=2, n_actions=2, eval_preference=(1.0,))
    with pytest.raises(ValueError, match="indices into"):
        EnvelopeConfig(obs_dim=2, n_actions=2, objectives=(0, 7))
    ln = chain_learner()
    assert ln.draw_preferences(3).shape == (3, 2)  # train mode: random
    ln.train_mode = False
    assert ln.draw_preferences(2).tolist() == [[0.5, 0.5], [0.5, 0.5]]


def test_checkpoint_round_trip_keeps_weights_counters_and_refuses_other_files(tmp_path):
    ln = chain_learner()
    ln.observe(*chain_transitions(16))
    path = ln.save(tmp_path / "env.pt", meta={"note": "x"})
    again = EnvelopeLearner.load(path)
    x, w = np.array([S0, S1]), np.array([[0.3, 0.7], [0.9, 0.1]], np.float32)
    assert np.array_equal(again.q_values(x, w), ln.q_values(x, w))
    assert (again.env_steps, again.grad_steps) == (ln.env_steps, ln.grad_steps) and again.resumed
    assert again.meta == {"note": "x"} and again.cfg == ln.cfg
    torch.save({"format": 1, "config": {}}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a Skylane Envelope checkpoint"):
        EnvelopeLearner.load(tmp_path / "other.pt")
