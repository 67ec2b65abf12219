"""The agent host (Algorithm 2): directives on LLM ticks, RPMs + tele every tick, rewards → reflection,
memory and DDQN transitions, reassignment, checkpoints. Real rule policy, real torch, real memory."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.cognition.memory import InProcessMemory
from skylane.cognition.policy import Outcome, OutcomeKind
from skylane.cognition.rule import RuleUavPolicy
from skylane.schemas import (
    AgentAssignment,
    AgentConfig,
    EpisodeStop,
    Maneuver,
    ObservationBatch,
    ScenarioConfig,
    TeleKind,
    TeleSelector,
    UavObservation,
)
from skylane.schemas.agent import OBSERVATION_COLUMNS, TeleHints
from skylane.sim.drone import hover_rpm, load_drone_model
from skylane.uav_agent.ddqn import DdqnConfig, DdqnPool
from skylane.uav_agent.host import AgentHost
from skylane.uav_agent.tele_state import n_tele_actions, tele_state_dim

DRONE = load_drone_model()
N_BS = 4


def scenario(**agents) -> ScenarioConfig:
    base = {"tele_selector": TeleSelector.stay, "ddqn_checkpoint": None}
    return ScenarioConfig(n_uavs=4, seed=1, agents=AgentConfig(**(base | agents)))


def assignment(sc: ScenarioConfig, uavs=(0, 1), host="h1", ep="ep1", tick=0) -> AgentAssignment:
    return AgentAssignment(
        episode_id=ep,
        tick=tick,
        host_id=host,
        uav_ids=list(uavs),
        drone=DRONE,
        targets_m=[(900.0, 100.0 + 50 * u, 150.0) for u in uavs],
        n_bs=N_BS,
        scenario=sc,
    )


def observation(uav: int, tick: int, reward=None, llm=False, **kw) -> UavObservation:
    base = dict(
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
        llm_tick=llm,
    )
    return UavObservation(**(base | kw))


class HoverDecoder:
    """Test double with the MotionDecoder signature (the sim engineer's G): hover RPMs, directives recorded."""

    def __init__(self, drone, n_uavs, tick_s, altitude_band_m, no_fly_zones=None):
        self.n, self.hover = n_uavs, hover_rpm(drone)
        self.directives = [None] * n_uavs

    def set_directive(self, i, directive, position_m, target_m):
        self.directives[i] = directive

    def act(self, positions_m, velocities_mps, euler_rad, angular_velocity_radps):
        assert positions_m.shape == (self.n, 3)
        return np.full((self.n, 4), self.hover)


def make_host(**kw) -> AgentHost:
    kw.setdefault("decoder_factory", HoverDecoder)
    kw.setdefault("policy_factory", lambda sc: RuleUavPolicy())
    return AgentHost("h1", InProcessMemory(), **kw)


def small_ddqn(**kw) -> DdqnConfig:
    """A learner for N_BS that starts updating almost at once (train-mode tests)."""
    return DdqnConfig(obs_dim=tele_state_dim(N_BS), n_actions=n_tele_actions(N_BS), train_frequency=1, seed=0, **kw)


def batch(obs, hints=None, tick=None) -> ObservationBatch:
    return ObservationBatch.of(obs, hints, tick=obs[0].tick if tick is None else tick)


def test_first_tick_gives_directives_rpms_and_outcome_counts():
    host = make_host()
    assert host.assign(assignment(scenario())).accepted
    out = host.act(batch([observation(0, 0, llm=True), observation(1, 0, llm=True)]))
    assert [a.uav_id for a in out.actions] == [0, 1]
    assert all(a.directive is not None and a.directive.maneuver is Maneuver.cruise for a in out.actions)
    assert all(a.directive_source == "rule" for a in out.actions)
    assert out.outcomes == {"rule": 2} and out.decision_latency_s > 0
    assert out.actions[0].rpm == pytest.approx((hover_rpm(DRONE),) * 4)
    assert all(a.tele.kind is TeleKind.stay for a in out.actions)
    # a plain tick keeps the directive: no new one, no outcome
    out = host.act(batch([observation(0, 1), observation(1, 1)]))
    assert all(a.directive is None for a in out.actions) and out.outcomes == {}


def test_bad_reward_reflects_once_per_epoch_and_goes_to_memory():
    host = make_host()
    host.assign(assignment(scenario()))
    host.act(batch([observation(0, 0, llm=True), observation(1, 0, llm=True)]))
    crash = [0.1, 1.0, -100.0, 0.0]
    ok = [0.1, 1.0, 0.0, 0.0]
    out = host.act(batch([observation(0, 1, reward=crash), observation(1, 1, reward=ok)]))
    assert len(out.reflections) == 1
    r = out.reflections[0]
    assert r.agent_id == "uav-0" and r.tier == "uav" and r.source == "rule" and r.tick == 0
    assert r.scalar_reward == pytest.approx(-98.9) and "collision" in r.note
    assert host.memory.count("uav-0") == 1 and host.memory.count("uav-1") == 0
    hit = host.memory.query("uav-0", np.zeros(22), 1)[0].record
    assert hit.correction == r.note and hit.reward == crash and hit.action.startswith("cruise")
    # still the same epoch: no second reflection
    out = host.act(batch([observation(0, 2, reward=crash), observation(1, 2, reward=ok)]))
    assert out.reflections == []
    # next LLM tick closes the epochs: uav-1's good epoch becomes a positive exemplar (c = ∅)
    host.act(batch([observation(0, 20, reward=ok, llm=True), observation(1, 20, reward=ok, llm=True)]))
    assert host.memory.count("uav-0") == 1 and host.memory.count("uav-1") == 1
    rec = host.memory.query("uav-1", np.zeros(22), 1)[0].record
    assert rec.correction == "" and rec.reward == pytest.approx(ok)


def test_a_uav_that_stopped_flying_still_gets_its_last_reward():
    """A crash deactivates the UAV: its penalty arrives as a final reward (no observation, no action)."""
    host = make_host()
    host.assign(assignment(scenario()))
    host.act(batch([observation(0, 0, llm=True), observation(1, 0, llm=True)]))
    crash = [0.1, 1.0, -100.0, 0.0]
    # uav-0 crashed after tick 0: tick 1's batch has uav-1's observation and uav-0's final reward
    out = host.act(
        batch([observation(1, 1, reward=[0.1, 1.0, 0.0, 0.0])]).model_copy(
            update={"final_uav_ids": [0], "final_rewards": [crash]}
        )
    )
    assert out.uav_ids == [1] and [r.agent_id for r in out.reflections] == ["uav-0"]
    hit = host.memory.query("uav-0", np.zeros(22), 1)[0].record
    assert hit.reward == crash and hit.next_observation == ""  # no o' for a UAV that stopped
    # the episode's end: a batch with no observations, only the last rewards
    end = ObservationBatch.of([observation(1, 2)]).model_copy(
        update={
            "uav_ids": [],
            **{c: [] for c in OBSERVATION_COLUMNS},
            "neighbour_offsets": [0],
            "final_uav_ids": [1],
            "final_rewards": [crash],
        }
    )
    end = ObservationBatch.model_validate(end.model_dump())
    out = host.act(end)
    assert out.uav_ids == [] and out.rpm.shape == (0, 4) and [r.agent_id for r in out.reflections] == ["uav-1"]
    with pytest.raises(ValueError, match="final UAV 7 is not assigned"):
        host.act(end.model_copy(update={"final_uav_ids": [7]}))
    with pytest.raises(ValueError, match="cannot also have an observation"):
        ObservationBatch.of([observation(1, 3)], final_uav_ids=[1], final_rewards=[crash])


def test_memory_retrieval_feeds_the_policy_and_the_ablation_turns_it_off():
    seen = []

    class Spy(RuleUavPolicy):
        def decide(self, contexts):
            seen.append([len(c.memories) for c in contexts])
            return super().decide(contexts)

    for memory_on, want in ((True, [1]), (False, [0])):
        seen.clear()
        host = make_host(policy_factory=lambda sc: Spy())
        host.assign(assignment(scenario(memory=memory_on), uavs=(0,)))
        host.act(batch([observation(0, 0, llm=True)]))
        host.act(batch([observation(0, 1, reward=[0.0, 0.0, -100.0, 0.0])]))  # reflection → 1 record
        host.act(batch([observation(0, 20, llm=True)]))
        assert seen[-1] == want


def test_contexts_carry_observations_only_for_a_policy_that_reads_them():
    seen = []

    class Spy(RuleUavPolicy):
        def decide(self, contexts):
            seen.append([(c.agent_id, None if c.observation is None else c.observation.uav_id) for c in contexts])
            return super().decide(contexts)

    class Reader(Spy):
        reads_observation = True

    # a batch in another order than the assignment: contexts and directives still go to the right UAVs
    obs = [observation(1, 0, llm=True), observation(0, 0, llm=True)]
    for policy, want in ((Spy, [("uav-1", None), ("uav-0", None)]), (Reader, [("uav-1", 1), ("uav-0", 0)])):
        seen.clear()
        host = make_host(policy_factory=lambda sc, p=policy: p())
        host.assign(assignment(scenario()))
        out = host.act(batch(obs))
        assert seen == [want]
        assert [d.uav_id for d in out.directives] == [1, 0]


def test_greedy_selector_hands_over_to_a_clearly_better_bs_and_respects_offload():
    host = make_host()
    host.assign(assignment(scenario(tele_selector=TeleSelector.greedy)))
    hints = [
        TeleHints(best_sinr_db_per_bs=[2.0, 9.0, 1.0, 0.0], haps_sinr_db=-5.0, node_loads=[1, 1, 0, 0, 0]),
        TeleHints(best_sinr_db_per_bs=[2.0, 3.0, 1.0, 0.0], haps_sinr_db=20.0, node_loads=[1, 1, 0, 0, 0]),
    ]
    out = host.act(batch([observation(0, 0, llm=True), observation(1, 0, llm=True)], hints))
    assert out.actions[0].tele.kind is TeleKind.handover and out.actions[0].tele.target_bs == 1
    assert out.actions[1].tele.kind is TeleKind.request_haps
    # once the HAPS offloads UAV 1 it stops asking for the HAPS (3 dB better BS: no switch either)
    out = host.act(batch([observation(0, 1), observation(1, 1, haps_directive="offload")], hints))
    assert out.actions[1].tele.kind is TeleKind.stay


def test_under_greedy_association_the_hosts_own_selector_is_not_asked() -> None:
    """The w/o-meta-controller ablation: the channel associates greedily and ignores tele actions, so the
    host sends 'stay' without asking its selector; a DDQN that learns is still asked (its transitions need
    the actions), and the same UAVs ask for a better BS under the meta-controller's association."""
    from skylane.schemas import ChannelConfig
    from skylane.schemas.channel_config import AssociationMode

    hints = [TeleHints(best_sinr_db_per_bs=[2.0, 9.0, 1.0, 0.0], haps_sinr_db=-5.0, node_loads=[1, 1, 0, 0, 0])] * 2
    obs = [observation(0, 0, llm=True), observation(1, 0, llm=True)]
    asked: list[int] = []
    for mode, train, want_asked in ((AssociationMode.greedy, False, 0), (AssociationMode.greedy, True, 1),
                                    (AssociationMode.controlled, False, 1)):  # fmt: skip
        pool = DdqnPool(small_ddqn())
        pool.set_train(train)
        select = pool.learner(0).act
        pool.learner(0).act = lambda s, m, _f=select: (asked.append(1), _f(s, m))[1]
        host = make_host(ddqn=pool)
        sc = scenario(tele_selector=TeleSelector.ddqn, ddqn_train=train)
        sc = sc.model_copy(update={"channel": ChannelConfig(association_mode=mode)})
        host.assign(assignment(sc))
        asked.clear()
        out = host.act(batch(obs, hints))
        assert len(asked) == want_asked
        if not want_asked:
            assert [a.tele.kind for a in out.actions] == [TeleKind.stay, TeleKind.stay]


def test_ddqn_train_mode_fills_replay_and_learns_from_last_reward():
    pool = DdqnPool(small_ddqn(learning_starts=8, batch_size=4))
    pool.set_train(True)
    host = make_host(ddqn=pool)
    host.assign(assignment(scenario(tele_selector=TeleSelector.ddqn, ddqn_train=True)))
    hints = [TeleHints(best_sinr_db_per_bs=[2.0, 9.0, 1.0, 0.0], node_loads=[2, 0, 0, 0, 0])] * 2
    for k in range(12):
        rew = None if k == 0 else [0.1, 1.0, 0.0, -1.0]
        out = host.act(
            batch([observation(0, k, reward=rew, llm=k == 0), observation(1, k, reward=rew, llm=k == 0)], hints)
        )
        for a in out.actions:
            assert a.tele.kind is not TeleKind.handover or a.tele.target_bs != 0  # masked: already on bs0
    ln = pool.learner(0)
    assert ln.replay.size == 22  # 11 completed ticks × 2 UAVs
    assert ln.replay.rewards[0] == pytest.approx(0.0)  # R_tele − C_HO = 1 − 1
    assert ln.grad_steps > 0 and "losses/td_loss" in ln.last_metrics
    # a tick gap (no observation at k−1) must not create a transition
    host.act(batch([observation(0, 30, reward=[0, 1, 0, 0])], hints[:1]))
    assert ln.replay.size == 22


def test_unknown_uav_unknown_episode_and_duplicates_are_refused():
    host = make_host()
    with pytest.raises(ValueError, match="no UAVs on host"):
        host.act(batch([observation(0, 0)]))
    host.assign(assignment(scenario()))
    with pytest.raises(ValueError, match="UAV 3 is not assigned"):
        host.act(batch([observation(3, 0)]))
    with pytest.raises(ValueError, match="twice"):
        host.act(batch([observation(0, 0), observation(0, 0)]))
    assert not host.assign(assignment(scenario(), host="other")).accepted


def test_reassignment_adds_uavs_mid_episode_and_keeps_directives():
    host = make_host()
    host.assign(assignment(scenario(), uavs=(0,)))
    host.act(batch([observation(0, 0, llm=True)]))
    ack = host.assign(assignment(scenario(), uavs=(2, 3), tick=5))
    assert ack.accepted and "3 UAVs" in ack.detail
    out = host.act(batch([observation(0, 6), observation(2, 6), observation(3, 6)]))
    assert [a.directive is None for a in out.actions] == [True, False, False]  # new UAVs get one at once
    assert out.outcomes == {"rule": 2}


def test_checkpoint_mismatch_is_refused_with_a_clear_reason(tmp_path):
    cfg = DdqnConfig(obs_dim=tele_state_dim(2), n_actions=n_tele_actions(2))
    path = DdqnPool(cfg).save(tmp_path / "b2.pt")
    host = make_host()
    ack = host.assign(assignment(scenario(tele_selector=TeleSelector.ddqn, ddqn_checkpoint=str(path))))
    assert not ack.accepted and "B=4" in ack.detail
    ack = host.assign(assignment(scenario(tele_selector=TeleSelector.ddqn, ddqn_checkpoint=str(tmp_path / "x.pt"))))
    assert not ack.accepted and "not found" in ack.detail


def test_end_flushes_memory_and_train_mode_saves_a_checkpoint(tmp_path):
    host = make_host(checkpoint_dir=tmp_path)
    host.assign(assignment(scenario(tele_selector=TeleSelector.ddqn, ddqn_train=True)))
    host.act(batch([observation(0, 0, llm=True), observation(1, 0, llm=True)]))
    host.act(batch([observation(0, 1, reward=[0, 1, 0, 0]), observation(1, 1, reward=[0, 1, 0, 0])]))
    ack = host.end(EpisodeStop(episode_id="ep1"))
    assert ack.accepted and "checkpoint" in ack.detail
    assert (tmp_path / "ep1-h1.pt").is_file()
    assert host.memory.count("uav-0") == 1 and host.episodes() == []
    assert not host.end(EpisodeStop(episode_id="ep1")).accepted


def test_llm_exchanges_are_logged_when_the_backend_has_prompts():
    class Scripted(RuleUavPolicy):
        label = "openai"

        def decide(self, contexts):
            return [
                Outcome(
                    value=o.value,
                    kind=OutcomeKind.valid,
                    backend="openai",
                    model="m",
                    latency_s=0.25,
                    prompt="P",
                    answer="{}",
                )
                for o in super().decide(contexts)
            ]

    host = make_host(policy_factory=lambda sc: Scripted())
    host.assign(assignment(scenario(), uavs=(0,)))
    out = host.act(batch([observation(0, 0, llm=True)]))
    assert out.outcomes == {"valid": 1} and out.actions[0].directive_source == "openai"
    assert out.actions[0].decision_latency_s == pytest.approx(0.25)
    assert len(out.exchanges) == 1 and out.exchanges[0].prompt == "P" and out.exchanges[0].tier == "uav"


def test_realtime_llm_runs_async_and_the_decoder_keeps_flying_meanwhile():
    import threading

    release = threading.Event()

    class Slow(RuleUavPolicy):
        label = "ollama"

        def decide(self, contexts):
            release.wait(5.0)
            return [
                o.model_copy(update={"kind": OutcomeKind.valid, "backend": "ollama"}) for o in super().decide(contexts)
            ]

    host = make_host(policy_factory=lambda sc: Slow())
    sc = ScenarioConfig.model_validate({**scenario().model_dump(), "mode": "realtime"})
    host.assign(assignment(sc, uavs=(0,)))
    out = host.act(batch([observation(0, 0, llm=True)]))  # returns at once: rule directive meanwhile
    assert out.outcomes == {"rule": 1} and out.actions[0].directive_source == "rule"
    out = host.act(batch([observation(0, 1)]))
    assert out.outcomes == {}
    release.set()
    for k in range(2, 50):
        out = host.act(batch([observation(0, k)]))
        if out.outcomes:
            break
        threading.Event().wait(0.02)
    assert out.outcomes == {"valid": 1}


def test_default_scenario_loads_the_committed_checkpoint():
    from skylane.schemas import scenarios

    sc = scenarios.load("default")
    assert sc.agents.tele_selector is TeleSelector.ddqn and sc.agents.ddqn_checkpoint == "default"
    host = make_host()
    a = assignment(sc, uavs=(0, 1))
    assert host.assign(a).accepted
    out = host.act(
        batch(
            [observation(0, 0, llm=True), observation(1, 0, llm=True)],
            [TeleHints(best_sinr_db_per_bs=[2.0, 9.0, 1.0, 0.0], node_loads=[2, 0, 0, 0, 0])] * 2,
        )
    )
    assert len(out.actions) == 2


def test_per_uav_ddqn_parameters_learn_separately():
    pool = DdqnPool(small_ddqn(learning_starts=4, batch_size=2), shared=False)
    pool.set_train(True)
    host = make_host(ddqn=pool)
    host.assign(assignment(scenario(tele_selector=TeleSelector.ddqn, ddqn_train=True, ddqn_shared=False)))
    for k in range(6):
        rew = None if k == 0 else [0.0, 2.0, 0.0, 0.0]
        host.act(batch([observation(0, k, reward=rew, llm=k == 0), observation(1, k, reward=rew, llm=k == 0)]))
    a, b = pool.learner(0), pool.learner(1)
    assert a is not b and a.replay.size == b.replay.size == 5
    assert a.grad_steps > 0 and b.grad_steps > 0
    x = a.replay.obs[:1]
    assert not np.allclose(a.q_values(x), b.q_values(x))  # own init seeds, own updates


def test_two_hosts_fed_the_same_batches_answer_identically():
    from skylane.schemas import scenarios

    sc = scenarios.load("default")  # ddqn selector with the committed checkpoint, eval mode
    hints = [TeleHints(best_sinr_db_per_bs=[2.0, 9.0, 1.0, 0.0], node_loads=[2, 0, 0, 0, 0])] * 2
    replies = []
    for _ in range(2):
        host = make_host(decoder_factory=None)  # the real motion decoder
        host.assign(assignment(sc, uavs=(0, 1)))
        seq = []
        for k in range(25):
            rew = None if k == 0 else [0.1, 3.0, -100.0 if k == 7 else 0.0, 0.0]
            out = host.act(
                batch(
                    [observation(0, k, reward=rew, llm=k % 20 == 0), observation(1, k, reward=rew, llm=k % 20 == 0)],
                    hints,
                )
            )
            seq.append(
                out.model_dump(
                    mode="json",
                    exclude={
                        "decision_latency_s": True,
                        "directives": {"__all__": {"decision_latency_s"}},
                        "reflections": True,
                    },
                )
            )
            seq.append([r.note for r in out.reflections])
        replies.append(seq)
    assert replies[0] == replies[1]


def test_an_episode_compiles_its_kernels_at_assign_not_on_a_tick():
    """numba compiles one specialization per argument-type combination (seconds when its cache is cold):
    the warm-ups at assign must use exactly the types of a tick's calls."""
    from skylane.uav_agent import decoder_kernel, host_kernel

    kernels = (host_kernel.tele_rows, host_kernel.book_rows, decoder_kernel.step)
    host = AgentHost("h1", InProcessMemory())  # the real decoder
    host.assign(assignment(scenario(tele_selector=TeleSelector.ddqn)))
    before = [len(k.signatures) for k in kernels]
    hints = [TeleHints(best_sinr_db_per_bs=[2.0, 9.0, 1.0, 0.0], haps_sinr_db=3.0, node_loads=[1, 1, 0, 0, 0])] * 2
    for k in range(3):
        rew = None if k == 0 else [0.1, 1.0, 0.0, -1.0]
        host.act(batch([observation(0, k, reward=rew, llm=k == 0), observation(1, k, reward=rew, llm=k == 0)], hints))
    assert [len(k.signatures) for k in kernels] == before
