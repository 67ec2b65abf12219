"""How the runner takes a host's answer: its own UAVs' RPMs and tele actions, nothing for UAVs it does not fly."""

from __future__ import annotations

import numpy as np

from skylane.schemas import ActionBatch, TeleAction, TeleKind
from skylane.schemas.network import TELE_STAY
from skylane.schemas.nodes import NO_NODE
from skylane.sim.episode import EpisodeRunner
from skylane.sim.metrics import EpisodeMetrics


def _runner() -> EpisodeRunner:
    r = EpisodeRunner.__new__(EpisodeRunner)  # only what _take_actions uses: the metrics (no bus traffic here)
    r.metrics = EpisodeMetrics(5, 0.05, 1e9)
    return r


def _batch(ids: list[int]) -> ActionBatch:
    return ActionBatch(
        episode_id="e",
        tick=7,
        uav_ids=ids,
        rpm=[(1000.0 + u, 2000.0 + u, 3000.0 + u, 4000.0 + u) for u in ids],
        tele_kind=[TeleAction(kind=TeleKind.handover, target_bs=u).codes[0] for u in ids],
        tele_target=ids,
    )


def test_own_uavs_taken_and_foreign_ones_ignored_with_an_event() -> None:
    for ids, allowed in (([3, 1], {1, 3}), ([3, 4, 1], {1, 3}), ([4], {1, 3})):
        r = _runner()
        rpm, answered = np.zeros((5, 4)), np.zeros(5, dtype=bool)
        tele = (np.full(5, TELE_STAY, dtype=np.int8), np.full(5, NO_NODE))
        r._take_actions(_batch(ids), allowed, rpm, tele, answered)
        for u in range(5):
            mine = u in ids and u in allowed
            assert answered[u] == mine
            assert rpm[u].tolist() == ([1000.0 + u, 2000.0 + u, 3000.0 + u, 4000.0 + u] if mine else [0.0] * 4)
            got = TeleAction.of_codes(int(tele[0][u]), int(tele[1][u]))
            assert got == (TeleAction(kind=TeleKind.handover, target_bs=u) if mine else TeleAction())
        foreign = [u for u in ids if u not in allowed]
        assert r.metrics.events == [f"tick 7: host answered for UAV {u} it does not fly; ignored" for u in foreign]
