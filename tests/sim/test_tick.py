"""The sim's pure tick core (skylane.sim.tick) on hand-built arrays: no bus, no world, no runner."""

from __future__ import annotations

import inspect
from types import SimpleNamespace

import numpy as np
import pytest

from skylane.schemas import NetworkState, RewardConfig, TeleAction, TeleKind
from skylane.schemas.network import TELE_HANDOVER, TELE_STAY
from skylane.schemas.nodes import HAPS, NO_NODE
from skylane.sim import tick as tk
from skylane.sim.metrics import EpisodeMetrics
from skylane.sim.rewards import uav_rewards


def _reply(ids: list[int]):
    rpm = np.array([(1000.0 + u, 2000.0 + u, 3000.0 + u, 4000.0 + u) for u in ids]).reshape(-1, 4)
    return ids, rpm, np.full(len(ids), TELE_HANDOVER, dtype=np.int8), np.array(ids, dtype=np.int64)


def test_a_reply_replaces_the_fallback_rows_of_the_hosts_own_uavs_only() -> None:
    for ids, allowed in (([3, 1], {1, 3}), ([3, 4, 1], {1, 3}), ([4], {1, 3}), ([], {1, 3})):
        acts = tk.fallback_actions(5, 500.0)
        foreign = tk.merge_reply(acts, *_reply(ids), allowed)
        assert foreign == [u for u in ids if u not in allowed]
        for u in range(5):
            mine = u in ids and u in allowed
            assert acts.answered[u] == mine
            assert acts.rpm[u].tolist() == ([1000.0 + u, 2000.0 + u, 3000.0 + u, 4000.0 + u] if mine else [500.0] * 4)
            got = TeleAction.of_codes(int(acts.kind[u]), int(acts.target[u]))
            assert got == (TeleAction(kind=TeleKind.handover, target_bs=u) if mine else TeleAction())
        assert tk.fallback_count(acts, np.array([True, True, False, True, True])) == 4 - sum(
            u in allowed for u in set(ids) if u != 2
        )


def test_the_fallback_is_stay_with_hover_or_a_copy_of_the_last_rpms() -> None:
    acts = tk.fallback_actions(3, 4200.0)
    assert (acts.rpm == 4200.0).all() and (acts.kind == TELE_STAY).all() and (acts.target == NO_NODE).all()
    last = np.arange(12.0).reshape(3, 4)
    again = tk.fallback_actions(3, 4200.0, last)
    again.rpm[0] = -1.0
    assert last[0].tolist() == [0.0, 1.0, 2.0, 3.0]  # a copy: the previous tick's arrays stay as they flew
    assert not again.answered.any() and again.tele[0] is again.kind


@pytest.mark.parametrize(
    ("misses", "realtime", "want"),
    [(1, False, (False, False)), (2, False, (True, False)), (3, False, (True, True)), (3, True, (True, False)),
     (tk.MAX_MISSES_REALTIME, True, (True, True))],
)  # fmt: skip
def test_missed_deadlines_lead_to_the_hold_law_then_to_dropping_the_host(misses, realtime, want) -> None:
    assert tk.miss_verdict(misses, realtime) == want


def test_the_plan_sends_each_host_its_flying_uavs_and_the_last_rewards_it_is_owed() -> None:
    active = np.array([True, False, True, False, False])
    stopped = tk.stopped_uavs(np.array([True, True, True, False, True]), active)
    assert stopped.tolist() == [False, True, False, False, True]
    assert tk.stopped_uavs(None, active).tolist() == [False] * 5
    plan = tk.host_plan({"a": [0, 1], "b": [3], "c": [2, 4]}, active, stopped)
    assert plan == [("a", [0], [1]), ("c", [2], [4])]  # b flies nothing and is owed nothing


def _net(m: int, wr: list[float], handover: list[bool]) -> NetworkState:
    return NetworkState(
        episode_id="e",
        tick=8,
        serving_node=np.array([0, HAPS, NO_NODE][:m]),
        serving_distance_m=np.array([100.0, 2e4, np.nan][:m]),
        sinr_db=np.array([5.0, 3.0, np.nan][:m]),
        rate_bps=np.array([2e7, 1e7, 0.0][:m]),
        weighted_rate_bps=np.array(wr),
        handover=np.array(handover),
        handover_count=np.zeros(m, dtype=np.int64),
        loads=np.array([1, 0, 1]),
        haps_load_bps=1e7,
        haps_capacity_bps=1e8,
        outage=np.array([2]),
    )


def _flown() -> tk.Flown:
    step = SimpleNamespace(
        collisions=np.array([[0, 2]]), no_fly_entries=[], out_of_airspace=[1], ground_contacts=[], completed=[]
    )
    terms = (np.array([50.0, 10.0, 300.0]), np.full((3, 4), 5000.0), np.zeros((3, 3)))
    return tk.Flown(7, np.array([True, True, True]), step, terms, fallbacks=1, misses=0, haps_action="offload")


def test_a_flown_tick_is_completed_with_the_next_network_state() -> None:
    cfg, length = RewardConfig(), np.array([500.0, 500.0, 500.0])
    flown = _flown()
    net = _net(3, [2e7, 5e6, 0.0], [False, True, False])
    r = tk.complete_reward(flown, net, cfg, length)
    dist, rpm, euler = flown.terms
    want = uav_rewards(
        dist, rpm, euler, net.weighted_rate_bps, np.array([True, False, True]), net.handover, cfg, length
    )
    np.testing.assert_array_equal(r, want)
    assert r[0, 2] < 0 and r[1, 2] == 0  # UAVs 0 and 2 collided
    assert r[1, 3] < 0 and r[0, 3] == 0  # UAV 1's handover, as the next state reports it
    other = tk.complete_reward(flown, _net(3, [2e7, 5e6, 0.0], [False, False, False]), cfg, length)
    assert other[1, 3] == 0 and other[1, 1] == r[1, 1]


def test_the_metrics_row_of_a_flown_tick() -> None:
    flown, net = _flown(), _net(3, [2e7, 5e6, 0.0], [False, True, False])
    reward = tk.complete_reward(flown, net, RewardConfig(), np.full(3, 500.0))
    rec = tk.tick_record(flown, reward, net, np.array([[0.0, 0.0, 150.0], [50.0, 0.0, 150.0], [99.0, 0.0, 150.0]]))
    params = inspect.signature(EpisodeMetrics.record_tick).parameters
    assert set(rec) == {p for p in params if p != "self"}  # every argument, by name
    m = EpisodeMetrics(3, 0.05, 1e8)
    m.record_tick(**rec)
    row = m.rows[0]
    assert (row["tick"], row["haps_users"], row["outage"], row["out_of_airspace"]) == (7, 1, 1, 1)
    assert (row["fallback_actions"], row["haps_action"], row["handovers"]) == (1, "offload", 1)


def test_the_timer_adds_one_call_or_more_of_the_last() -> None:
    m = EpisodeMetrics(1, 0.05, 1e8)
    with m.timed("channel"):
        pass
    with m.timed("channel", accumulate=True):
        pass
    with m.timed("physics"):
        pass
    assert len(m.latency_s["channel"]) == 1 and len(m.latency_s["physics"]) == 1
    assert m.latency_s["channel"][0] >= 0.0


def test_the_tick_messages_hand_arrays_over_by_reference_and_equal_their_validated_form() -> None:
    """In one process nothing converts the columns (the channel's arrays reach the host's batch as they are);
    over the wire the same message is one encode and one decode away (what validation gives)."""
    from skylane.channel.model import ChannelModel
    from skylane.schemas import ObservationBatch, ScenarioConfig
    from skylane.sim.obs_messages import TickObservations
    from skylane.sim.world import World

    sc = ScenarioConfig(n_uavs=6)
    world, ch = World(sc.sim, 6, 3), ChannelModel(sc.episode_channel(), 6, 3)
    arrays = ch.step(world.state().positions_m)
    net = arrays.to_message("e", 0)
    assert net.rate_bps is arrays.rate_bps and net.best_sinr_db_per_bs is arrays.best_sinr_db_per_bs
    assert NetworkState.model_validate_json(net.model_dump_json()) == net
    reward = np.zeros((6, 4))
    obs = TickObservations(world.observe(np.random.default_rng(1)), np.asarray(world.targets_m), "e", 0, net, reward,
                           None, True)  # fmt: skip
    whole = obs.batch(list(range(6)))
    assert whole.sinr_db is net.sinr_db and whole.serving_node is net.serving_node and whole.last_reward is reward
    for batch in (whole, obs.batch([4, 1], finals=[2])):
        again = ObservationBatch.model_validate_json(batch.model_dump_json())
        assert again == batch and again.model_dump_json() == batch.model_dump_json()


def test_a_hosts_batch_carries_exactly_its_uavs_neighbour_rows() -> None:
    """A batch of some UAVs (in any order, empty neighbour lists included) holds each one's neighbour rows of
    the whole tick, in that order, with offsets that start at 0."""
    from skylane.channel.model import ChannelModel
    from skylane.schemas import ScenarioConfig
    from skylane.sim.obs_messages import TickObservations
    from skylane.sim.observation import Observations
    from skylane.sim.world import World

    rng = np.random.default_rng(4)
    m = 7
    sc = ScenarioConfig(n_uavs=m)
    net = ChannelModel(sc.episode_channel(), m, 3).step(World(sc.sim, m, 3).state().positions_m).to_message("e", 0)
    counts = np.array([2, 0, 3, 1, 0, 4, 2])
    off = np.concatenate([[0], np.cumsum(counts)])
    p = int(off[-1])
    sensed = Observations(*(rng.normal(size=(m, 3)) for _ in range(4)), rng.normal(size=(m, 4)), off,
                          rng.integers(0, m, p), rng.normal(size=(p, 3)), rng.normal(size=(p, 3)))  # fmt: skip
    obs = TickObservations(sensed, np.zeros((m, 3)), "e", 0, net, None, None, False)
    for rows in ([5, 1, 2], [1, 4], [6, 0, 3, 5], []):
        b = obs.batch(rows)
        want = [np.arange(off[i], off[i + 1]) for i in rows]
        sel = np.concatenate(want) if want else np.zeros(0, np.int64)
        assert b.neighbour_offsets.tolist() == [0, *np.cumsum([len(w) for w in want]).tolist()]
        assert b.neighbour_ids.tolist() == sensed.nb_ids[sel].tolist()
        assert np.array_equal(b.neighbour_rel_position_m, sensed.nb_rel_position_m[sel])
        assert np.array_equal(b.neighbour_rel_velocity_mps, sensed.nb_rel_velocity_mps[sel])
