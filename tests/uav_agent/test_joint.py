"""The joint policy path of the agent host (agents.motion_selector: joint): the joint state and mask, decisions
every period_ticks through the motion decoder, held intents, tele actions only at decisions, decision-step
transitions (mean reward, terminal on a crash, dropped at the episode's end), ddqn-joint learning a tiny task,
checkpoint loading and refusals. Real host, real torch, real rule-free policies."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.cognition.discretize import UavArrays, uav_embeddings
from skylane.cognition.memory import InProcessMemory
from skylane.schemas import AgentAssignment, AgentConfig, ObservationBatch, ScenarioConfig, TeleKind, UavObservation
from skylane.schemas.agent import OBSERVATION_COLUMNS, TeleHints
from skylane.schemas.intents import INTENT_NAMES, N_INTENTS, intent, intent_index, joint_action, split_joint_action
from skylane.schemas.joint_config import JointAlgorithm
from skylane.sim.drone import hover_rpm, load_drone_model
from skylane.uav_agent.ddqn import DdqnPool
from skylane.uav_agent.envelope import EnvelopeLearner
from skylane.uav_agent.host import AgentHost
from skylane.uav_agent.joint import (
    JOINT_GAMMA,
    JOINT_REWARD_WEIGHTS,
    DdqnJoint,
    EnvelopeJoint,
    absorbing_reward,
    arrived_mask,
    checkpoint_meta,
    envelope_config,
    joint_ddqn_config,
    load_joint_policy,
)
from skylane.uav_agent.joint_state import joint_inputs, joint_mask, joint_state_dim
from skylane.uav_agent.tele import ExternalSelector
from skylane.uav_agent.tele_state import tele_inputs, tele_state_dim

DRONE = load_drone_model()
N_BS = 4
N_TELE = N_BS + 2


def scenario(period: int = 5, **joint) -> ScenarioConfig:
    agents = AgentConfig(
        motion_selector="joint",
        joint={"algorithm": "ddqn", "checkpoint": None, "period_ticks": period, **joint},
        ddqn_train=True,
    )
    return ScenarioConfig(n_uavs=4, seed=1, agents=agents)


def assignment(sc: ScenarioConfig, uavs=(0, 1)) -> AgentAssignment:
    return AgentAssignment(
        episode_id="ep1",
        tick=0,
        host_id="h1",
        uav_ids=list(uavs),
        drone=DRONE,
        targets_m=[(900.0, 100.0 + 50 * u, 150.0) for u in uavs],
        n_bs=N_BS,
        scenario=sc,
    )


def observation(uav: int, tick: int, reward=None) -> UavObservation:
    return UavObservation(
        episode_id="ep1",
        tick=tick,
        uav_id=uav,
        position_m=(100.0 + tick * 0.5, 100.0 + 50 * uav, 150.0),
        velocity_mps=(10.0, 0.0, 0.0),
        euler_rad=(0.0, 0.0, 0.0),
        angular_velocity_radps=(0.0, 0.0, 0.0),
        rpm=(5000.0,) * 4,
        target_m=(900.0, 100.0 + 50 * uav, 150.0),
        serving_node=0,
        sinr_db=2.0,
        rate_bps=8e6,
        weighted_rate_bps=4e6,
        last_reward=reward,
        llm_tick=tick % 20 == 0,
    )


HINTS = TeleHints(best_sinr_db_per_bs=[2.0, 9.0, 1.0, 0.0], node_loads=[2, 0, 0, 0, 0])


def batch(uavs, tick: int, reward=None) -> ObservationBatch:
    return ObservationBatch.of([observation(u, tick, reward) for u in uavs], [HINTS] * len(uavs), tick=tick)


class RecordingDecoder:
    """Test double with the MotionDecoder signature: hover RPMs, every set_directive call recorded."""

    def __init__(self, drone, n_uavs, tick_s, altitude_band_m, no_fly_zones=None):
        self.n, self.hover = n_uavs, hover_rpm(drone)
        self.calls: list[tuple[int, object]] = []

    def set_directive(self, i, directive, position_m, target_m):
        self.calls.append((i, directive))

    def act(self, positions_m, velocities_mps, euler_rad, angular_velocity_radps):
        return np.full((self.n, 4), self.hover)


def make_host() -> AgentHost:
    return AgentHost("h1", InProcessMemory(), decoder_factory=RecordingDecoder)


def learning_host(sc: ScenarioConfig, **cfg) -> tuple[AgentHost, DdqnJoint]:
    """A host flying ``sc``'s UAVs 0 and 1 with a ddqn-joint learner in train mode handed to it (``cfg``:
    joint_ddqn_config overrides)."""
    pol = DdqnJoint(DdqnPool(joint_ddqn_config(N_BS, 0, **cfg)))
    pol.set_train(True)
    host = make_host()
    host.joint = pol
    assert host.assign(assignment(sc)).accepted
    return host, pol


def finals_only(uav: int, tick: int, reward) -> ObservationBatch:
    """A batch without observations, only ``uav``'s last reward (it stopped flying after the previous tick)."""
    b = ObservationBatch.of([observation(uav, tick)], tick=tick).model_copy(
        update={
            "uav_ids": [],
            **{c: [] for c in OBSERVATION_COLUMNS},
            "neighbour_offsets": [0],
            "final_uav_ids": [uav],
            "final_rewards": [reward],
        }
    )
    return ObservationBatch.model_validate(b.model_dump())


def test_joint_state_stacks_tele_state_phi_and_the_current_intent():
    b = batch([0, 1], 3)
    rpm = np.full((2, 4), 4000.0)
    off = np.array([False, True])
    cur = np.array([-1, intent_index("lane_left")])
    sc = ScenarioConfig()
    states, mask = joint_inputs(
        b, rpm, off, cur, n_bs=N_BS, rpm_max=DRONE.rpm_max, sim=sc.sim, quota_per_node=sc.channel.quota_per_node
    )
    td = tele_state_dim(N_BS)
    assert states.shape == (2, joint_state_dim(N_BS)) == (2, td + 22 + N_INTENTS) and states.dtype == np.float32
    tele, tmask = tele_inputs(
        b, rpm, off, n_bs=N_BS, rpm_max=DRONE.rpm_max, airspace_m=sc.sim.airspace_m, quota_per_node=5
    )
    assert np.array_equal(states[:, :td], tele)
    assert np.array_equal(states[:, td : td + 22], uav_embeddings(UavArrays.of_batch(b, [0, 1]), sc.sim))
    assert states[0, td + 22 :].sum() == 0 and states[1, td + 22 + intent_index("lane_left")] == 1
    assert mask.shape == (2, N_INTENTS * N_TELE)
    for a in range(mask.shape[1]):  # every intent, with the tele mask of its tele index
        _, t = split_joint_action(a, N_BS)
        assert mask[0, a] == tmask[0, t] and mask[1, a] == tmask[1, t]
    assert not mask[0, joint_action(2, 1, N_BS)]  # no handover to the serving BS 0
    assert not mask[1, joint_action(0, N_TELE - 1, N_BS)]  # offloaded: no HAPS request
    assert joint_mask(np.ones((3, N_TELE), bool)).all()


def test_external_joint_actions_decide_every_period_hold_intents_and_hand_over_only_at_decisions():
    """The env's hand-off (ExternalSelector), answered by the test: the actions it gets are what flies."""
    script = {
        0: [joint_action(intent_index("cruise"), 0, N_BS)] * 2,
        5: [joint_action(intent_index("cruise"), 2, N_BS), joint_action(intent_index("lane_left"), 0, N_BS)],
    }
    requests = []

    def deliver(req):
        requests.append(req)
        sel.answer(req.batch.tick, np.array(script[req.batch.tick]))

    sel = ExternalSelector(deliver, timeout_s=5.0)
    sel.open("ep1")
    host = make_host()
    host.external = sel
    assert host.assign(assignment(scenario(algorithm="external"))).accepted
    outs = [host.act(batch([0, 1], k, None if k == 0 else [0.1, 1.0, 0.0, 0.0])) for k in range(7)]
    assert [r.batch.tick for r in requests] == [0, 5]  # asked only at decisions
    assert requests[0].states.shape == (2, joint_state_dim(N_BS)) and requests[0].mask.shape == (2, 60)
    assert not requests[0].mask[0, joint_action(0, 1, N_BS)]  # the serving BS is masked in the joint space
    assert [(d.uav_id, d.directive) for d in outs[0].directives] == [(0, intent("cruise")), (1, intent("cruise"))]
    assert {d.source for d in outs[0].directives} == {"external"} and outs[0].outcomes == {"external": 2}
    # tick 5: uav-0 chose cruise again (held: no new directive), uav-1 changes to lane_left
    assert [(d.uav_id, d.directive) for d in outs[5].directives] == [(1, intent("lane_left"))]
    decoder = host._episodes["ep1"].decoder
    assert [(i, d) for i, d in decoder.calls] == [
        (0, intent("cruise")),
        (1, intent("cruise")),
        (1, intent("lane_left")),
    ]
    # tele actions fly only on the decision tick; in between, 'stay'
    tele0 = [o.tele[0] for o in outs]
    assert tele0[5].kind is TeleKind.handover and tele0[5].target_bs == 1
    assert all(t.kind is TeleKind.stay for k, t in enumerate(tele0) if k != 5)
    assert all(o.directives == [] and o.outcomes == {} for k, o in enumerate(outs) if k not in (0, 5))


def test_ddqn_joint_transitions_carry_the_mean_reward_end_on_a_crash_and_drop_at_the_episode_end():
    sc = scenario()
    host, pol = learning_host(sc, learning_starts=2, batch_size=2)
    for k in range(11):
        host.act(batch([0, 1], k, None if k == 0 else [0.1 * k, 1.0, 0.0, -1.0]))
    ln = pol.pool.learner(0)
    rb = ln.replay
    assert rb.size == 4  # decisions at 0, 5, 10: steps 0 and 1 of both UAVs are complete
    w = np.asarray(JOINT_REWARD_WEIGHTS)
    step0 = np.mean([[0.1 * k, 1.0, 0.0, -1.0] for k in range(1, 6)], axis=0) @ w  # ticks 0..4, booked at 1..5
    step1 = np.mean([[0.1 * k, 1.0, 0.0, -1.0] for k in range(6, 11)], axis=0) @ w
    assert rb.rewards[:4] == pytest.approx([step0, step0, step1, step1])
    assert np.array_equal(rb.next_obs[0], rb.obs[2]) and rb.terminated[:4].tolist() == [0, 0, 0, 0]
    assert ln.grad_steps > 0
    # uav-0 crashes during tick 10: batch 11 has uav-1 and uav-0's last reward → a terminal transition
    crash = [0.0, 1.0, -100.0, 0.0]
    host.act(batch([1], 11, [1.1, 1.0, 0.0, -1.0]).model_copy(update={"final_uav_ids": [0], "final_rewards": [crash]}))
    assert rb.size == 5 and rb.rewards[4] == pytest.approx(np.asarray(crash) @ w) and rb.terminated[4] == 1
    # the episode's end (tick n_ticks): uav-1's open step is a truncation, dropped
    out = host.act(finals_only(1, sc.n_ticks, crash))
    assert out.uav_ids == [] and rb.size == 5


def test_arrival_is_told_from_the_last_observed_position_and_valued_as_an_absorbing_goal():
    sim = ScenarioConfig().sim  # target radius 10 m, tick 0.05 s
    target = np.array([[900.0, 100.0, 150.0]] * 4)
    kin = np.zeros((4, 12))
    kin[:, 0:3] = target + np.array([[5.0, 0, 0], [10.5, 0, 0], [11.6, 0, 0], [11.7, 0, 0]])
    kin[:, 3] = [0.0, 0.0, 0.0, 15.0]  # the last one flies 0.75 m in its last tick
    assert arrived_mask(kin, target, sim).tolist() == [True, True, False, True]
    r = np.array([[0.5, 2.0], [0.1, -1.0]])
    out = absorbing_reward(r, np.array([True, False]), 0.9)
    assert out == pytest.approx(np.array([[5.0, 20.0], [0.1, -1.0]])) and r[0, 0] == 0.5  # a copy
    assert absorbing_reward(np.array([1.0, 2.0]), None, 0.9).tolist() == [1.0, 2.0]
    # the Envelope learner gets the same value on its objectives
    pol = EnvelopeJoint(EnvelopeLearner(envelope_config(N_BS, 0)))
    pol.set_train(True)
    d = joint_state_dim(N_BS)
    s0 = np.zeros((2, d), np.float32)
    rv = np.array([[0.7, 10.0, 0.0, 0.0], [0.2, 10.0, 0.0, -1.0]])
    pol.observe([0, 1], s0, np.array([0, 1]), rv, s0, np.ones(2, np.float32), arrived=np.array([True, False]))
    rb = pol.learner.replay
    assert rb.rewards[:2] == pytest.approx(np.array([[0.7 / (1 - JOINT_GAMMA), 0.0], [0.2, -1.0]]))


def test_a_mission_completion_ends_its_step_as_an_absorbing_goal_a_crash_as_a_plain_terminal():
    """Through the host: uav-0 stops next to its target (an arrival), uav-1 far from it (a crash)."""
    host, pol = learning_host(scenario(period=5), learning_starts=10**6)
    near = {"position_m": (895.0, 100.0, 150.0)}  # uav-0's target is (900, 100, 150)
    r = [0.6, 10.0, 0.0, 0.0]

    def obs(uavs, k):
        rows = [observation(u, k, None if k == 0 else r) for u in uavs]
        rows = [o.model_copy(update=near) if o.uav_id == 0 else o for o in rows]
        return ObservationBatch.of(rows, [HINTS] * len(rows), tick=k)

    for k in range(3):
        host.act(obs([0, 1], k))
    last = [0.9, 10.0, 0.0, 0.0]
    host.act(obs([1], 3).model_copy(update={"final_uav_ids": [0], "final_rewards": [last]}))
    crash = [0.1, 10.0, -100.0, 0.0]
    host.act(finals_only(1, 4, crash))
    rb = pol.pool.learner(0).replay
    w = np.asarray(JOINT_REWARD_WEIGHTS)
    arrival = np.mean([r, r, last], axis=0) @ w / (1 - JOINT_GAMMA)  # ticks 0, 1 booked at 1, 2; then the last
    crashed = np.mean([r, r, r, crash], axis=0) @ w
    assert rb.size == 2 and rb.terminated[:2].tolist() == [1, 1]
    assert rb.rewards[:2] == pytest.approx([arrival, crashed])


def test_ddqn_joint_learns_a_tiny_joint_task_with_a_known_answer():
    """A contextual bandit over the joint space (γ irrelevant: every step terminal): in state x_c the reward
    is 1 for the joint action 7·c + 3 and 0 otherwise; Q* = the reward, the greedy action is known."""
    cfg = joint_ddqn_config(N_BS, 0, learning_starts=10**6, batch_size=64, lr=3e-3, target_update_interval=50)
    pol = DdqnJoint(DdqnPool(cfg))
    pol.set_train(True)
    ln = pol.pool.learner(0)
    rng = np.random.default_rng(0)
    d, n_act = joint_state_dim(N_BS), N_INTENTS * N_TELE
    proto = np.eye(3, d, dtype=np.float32)
    best = np.array([3, 10, 17])
    c = rng.integers(0, 3, 4000)
    a = rng.integers(0, n_act, 4000)
    a[:1000] = best[c[:1000]]  # a share of the right answers, as ε-greedy exploration would find them
    r = np.zeros((4000, 4))
    r[:, 0] = (a == best[c]).astype(float)  # through w·R with w = 1: R_tran alone carries it
    pol.observe(list(range(4000)), proto[c], a, r, proto[c], np.ones(4000, np.float32))  # stored, scalarised
    assert ln.replay.size == 4000 and ln.replay.rewards[:4000].sum() == r.sum()
    losses = [ln.update()["losses/td_loss"] for _ in range(400)]
    assert np.mean(losses[-20:]) < 0.2 * np.mean(losses[:20])
    pol.set_train(False)
    assert pol.act([0, 1, 2], proto, np.ones((3, n_act), bool), None).tolist() == best.tolist()


def test_loading_checks_the_checkpoint_against_the_episode(tmp_path):
    pool = DdqnPool(joint_ddqn_config(3, 0))
    path = pool.save(tmp_path / "b3.pt", meta=checkpoint_meta(3, JointAlgorithm.ddqn))
    cfg = AgentConfig(motion_selector="joint", joint={"algorithm": "ddqn", "checkpoint": str(path)}).joint
    with pytest.raises(ValueError, match=r"does not fit this episode: n_bs 3 \(episode: 4\)"):
        load_joint_policy(cfg, 4, seed=0)
    assert isinstance(load_joint_policy(cfg, 3, seed=0), DdqnJoint)
    missing = cfg.model_copy(update={"checkpoint": str(tmp_path / "nope.pt")})
    with pytest.raises(ValueError, match=r"not found.*skylane lab train ddqn-joint"):
        load_joint_policy(missing, 4, seed=0)
    ext = cfg.model_copy(update={"algorithm": JointAlgorithm.external})
    with pytest.raises(ValueError, match="needs an RL environment"):
        load_joint_policy(ext, 4, seed=0)
    env_cfg = cfg.model_copy(update={"algorithm": JointAlgorithm.envelope})  # a DDQN file is no Envelope checkpoint
    with pytest.raises(ValueError, match="not a Skylane Envelope checkpoint"):
        load_joint_policy(env_cfg, 3, seed=0)
    # the host refuses such an episode at assign, with the reason
    host = make_host()
    sc = scenario().model_copy(update={"agents": AgentConfig(motion_selector="joint", joint=cfg)})
    ack = host.assign(assignment(sc))
    assert not ack.accepted and "does not fit this episode" in ack.detail
    assert INTENT_NAMES[0] == "hold"


def test_a_joint_episode_never_builds_the_edge_llm_policy():
    """Under a joint policy the edge backend is never asked: an LLM scenario whose server is unreachable
    flies (the directive path refuses it at assign, after its server check)."""
    from skylane.schemas import LlmConfig

    edge = LlmConfig(backend="ollama", base_url="http://127.0.0.1:9", preflight_timeout_s=0.5)
    joint = AgentConfig(edge=edge, motion_selector="joint", joint={"algorithm": "ddqn", "checkpoint": None})
    sc = scenario().model_copy(update={"agents": joint})
    host = AgentHost("h1", InProcessMemory(), decoder_factory=RecordingDecoder)  # the real policy factory
    assert host.assign(assignment(sc)).accepted
    assert host.act(batch([0, 1], 0)).outcomes == {"ddqn-joint": 2}
    directive = sc.model_copy(update={"agents": joint.model_copy(update={"motion_selector": "directive"})})
    ack = AgentHost("h2", InProcessMemory(), decoder_factory=RecordingDecoder).assign(
        assignment(directive).model_copy(update={"host_id": "h2"})
    )
    assert not ack.accepted


def test_ddqn_joint_config_is_the_one_its_shipped_checkpoint_was_trained_with():
    """The tele DDQN's replay and target period (DdqnConfig) are not ddqn-joint's: its command still trains
    with the configuration its shipped record states."""
    import json

    from skylane.uav_agent.checkpoints import DEFAULT_CHECKPOINTS
    from skylane.uav_agent.ddqn import DdqnConfig

    shipped = json.loads(DEFAULT_CHECKPOINTS[JointAlgorithm.ddqn].with_suffix(".json").read_text())["config"]
    cfg = joint_ddqn_config(4, seed=shipped["seed"]).to_dict()
    assert {k: cfg[k] for k in shipped} == shipped
    assert cfg["value_clip"] is False  # a field added after the checkpoint: off, as it was trained
    tele = DdqnConfig(obs_dim=tele_state_dim(4), n_actions=6)
    assert tele.value_clip is True
    assert (tele.buffer_size, tele.target_update_interval) != (
        shipped["buffer_size"],
        shipped["target_update_interval"],
    )
