"""The host's directive epochs (skylane.uav_agent.epochs) on hand-built rows: booking, reflection at most once
per epoch, the reflection's and the closed epoch's memory records."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.cognition.reports import Reports
from skylane.cognition.rule import RuleUavPolicy
from skylane.uav_agent.epochs import Epochs, pool_of

W = np.ones(4)
FEAT = {"progress": "far", "risk": "high"}
UAVS = [7, 8, 9]  # the UAV of each row


def _epochs() -> Epochs:
    e = Epochs()
    e.grow(3)
    e.begin(0, FEAT, "progress=far risk=high", np.array([0.0, 1.0]), 10)
    e.begin(2, FEAT, "progress=far risk=high", np.array([2.0, 3.0]), 10)
    e.action[0], e.action[2] = "cruise", "climb"
    return e  # row 1 has no epoch yet


def _book(e: Epochs, rows, r, k, reports):
    return e.book(
        np.asarray(rows, dtype=np.int64), np.asarray(r, dtype=np.float64), [UAVS[i] for i in rows],
        lambda bs: [""] * len(bs), k, w=W, rho=-10.0, policy=RuleUavPolicy(), reports=reports,
    )  # fmt: skip


def test_rewards_add_to_open_epochs_only_and_a_bad_one_reflects_once():
    e, rep = _epochs(), Reports("ep", "uav", log_prompts=False)
    good, bad = [0.1, 1.0, 0.0, 0.0], [0.1, 1.0, -100.0, 0.0]
    records = _book(e, [0, 1, 2], [good, good, bad], 11, rep)
    assert list(records) == ["uav-9"] and len(records["uav-9"]) == 1
    assert e.n.tolist() == [1, 0, 1] and np.allclose(e.rsum[0], good) and e.reflected.tolist() == [False, False, True]
    (r,) = rep.reflections
    assert (r.agent_id, r.tick, r.scalar_reward, r.source) == ("uav-9", 10, pytest.approx(-98.9), "rule")
    # the same epoch stays bad: no second reflection, but the reward is still booked
    assert _book(e, [2], [bad], 12, rep) == {} and len(rep.reflections) == 1 and e.n[2] == 2


def test_the_reflection_record_and_the_closed_epochs():
    e, rep = _epochs(), Reports("ep", "uav", log_prompts=False)
    good, bad = [0.2, 2.0, 0.0, 0.0], [0.0, 0.0, -100.0, -1.0]
    records = _book(e, [0, 2], [good, bad], 11, rep)
    (rec,) = records[pool_of(9)]
    assert (rec.observation, rec.action, rec.reward, rec.next_observation, rec.tick, rec.episode_id) == (
        "progress=far risk=high", "climb", bad, "", 10, "ep",
    )  # fmt: skip
    assert rec.correction == rep.reflections[0].note != "" and rec.embedding == [2.0, 3.0]
    _book(e, [0], [[0.4, 4.0, 0.0, 0.0]], 12, rep)
    closed = e.closed_records([0, 1, 2], UAVS, "ep", ["next-0", "next-1", "next-2"])
    # row 0: a positive exemplar with its mean reward; row 1 never had an epoch; row 2 reflected already
    assert list(closed) == ["uav-7"]
    (c,) = closed["uav-7"]
    assert c.reward == pytest.approx([0.3, 3.0, 0.0, 0.0]) and c.next_observation == "next-0" and c.correction == ""
    assert e.closed_records([0], UAVS, "ep", None)["uav-7"][0].next_observation == ""  # the episode's end


def test_begin_starts_afresh():
    e, rep = _epochs(), Reports("ep", "uav", log_prompts=False)
    _book(e, [2], [[0.0, 0.0, -100.0, 0.0]], 11, rep)
    e.begin(2, FEAT, "t", np.zeros(2), 20)
    assert (e.tick[2], e.n[2], e.reflected[2]) == (20, 0, False) and not e.rsum[2].any()
