"""ExternalSelector: the thread handoff between the host's act() and an environment's step(), and the
host's refusal of `tele_selector: external` when no environment is attached."""

from __future__ import annotations

import queue
import threading

import numpy as np
import pytest

from skylane.schemas import AgentAssignment, AgentConfig, ObservationBatch, ScenarioConfig, TeleSelector
from skylane.sim.drone import load_drone_model
from skylane.uav_agent.host import AgentHost
from skylane.uav_agent.tele import ExternalSelector, TeleRequest


def batch(ep: str, tick: int, n: int = 2) -> ObservationBatch:
    return ObservationBatch.model_construct(episode_id=ep, tick=tick, uav_ids=list(range(n)))


def select_in_thread(sel: ExternalSelector, b: ObservationBatch) -> tuple[threading.Thread, list]:
    out: list = []
    states, mask = np.zeros((b.n, 3), dtype=np.float32), np.ones((b.n, 6), dtype=bool)
    t = threading.Thread(target=lambda: out.append(sel.select(b.uav_ids, states, mask, b, np.zeros(b.n, bool))))
    t.start()
    return t, out


def test_handoff_returns_the_answer_of_that_tick():
    got: queue.Queue[TeleRequest] = queue.Queue()
    sel = ExternalSelector(got.put, timeout_s=5.0)
    sel.open("ep1")
    t, out = select_in_thread(sel, batch("ep1", 7))
    req = got.get(timeout=5.0)
    assert req.batch.tick == 7 and req.states.shape == (2, 3)
    with pytest.raises(RuntimeError, match="no tele decision pending for tick 6"):
        sel.answer(6, np.array([1, 2]))
    sel.answer(7, np.array([1, 2]))
    t.join(5.0)
    assert out[0].tolist() == [1, 2] and not sel.expired


def test_other_episodes_released_and_late_answers_get_stay():
    got: queue.Queue[TeleRequest] = queue.Queue()
    sel = ExternalSelector(got.put, timeout_s=0.1)
    sel.open("ep1")
    assert sel.select([0], None, None, batch("other", 0, 1), None).tolist() == [0]  # not the served episode
    t, out = select_in_thread(sel, batch("ep1", 0))
    t.join(5.0)  # nobody answers within timeout_s: stay, and the episode is abandoned
    assert out[0].tolist() == [0, 0] and sel.expired
    with pytest.raises(RuntimeError):
        sel.answer(0, np.array([1, 1]))
    assert sel.select([0, 1], None, None, batch("ep1", 1), None).tolist() == [0, 0]  # no wait once expired
    sel.timeout_s = 30.0
    sel.open("ep2")
    t, out = select_in_thread(sel, batch("ep2", 0))
    got.get(timeout=5.0)
    sel.release()  # a stop while the runner waits: it flies 'stay' at once
    t.join(5.0)
    assert not t.is_alive() and out[0].tolist() == [0, 0]


def test_host_refuses_external_without_an_environment():
    sc = ScenarioConfig(n_uavs=1, agents=AgentConfig(tele_selector=TeleSelector.external))
    a = AgentAssignment(
        episode_id="ep1",
        tick=0,
        host_id="h1",
        uav_ids=[0],
        drone=load_drone_model(),
        targets_m=[(900.0, 100.0, 150.0)],
        n_bs=4,
        scenario=sc,
    )
    host = AgentHost("h1")
    try:
        ack = host.assign(a)
        assert not ack.accepted and "tele_selector=external" in ack.detail
        host.external = ExternalSelector(lambda r: None, 1.0)
        assert host.assign(a).accepted
    finally:
        host.close()
