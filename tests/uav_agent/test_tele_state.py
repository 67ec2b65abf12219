"""Tele state layout, action mask and action decoding."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from skylane.schemas import ObservationBatch, TeleKind, UavObservation
from skylane.schemas.agent import TeleHints
from skylane.uav_agent.tele_state import decode_actions, n_tele_actions, tele_inputs, tele_state_dim


def obs(node, sinr=10.0, uav=0) -> UavObservation:
    return UavObservation(
        episode_id="e",
        tick=0,
        uav_id=uav,
        position_m=(500.0, 250.0, 150.0),
        velocity_mps=(20.0, 0.0, 0.0),
        euler_rad=(0.0, 0.0, 0.0),
        angular_velocity_radps=(0.0, 0.0, 0.0),
        rpm=(0.0,) * 4,
        target_m=(0.0, 0.0, 0.0),
        serving_node=node,
        sinr_db=None if node is None else sinr,
        rate_bps=25e6,
    )


def test_layout_one_hot_hints_and_flags():
    b = 4
    o = [obs(2, uav=0), obs(-1, uav=1), obs(None, uav=2)]
    hints = [TeleHints(best_sinr_db_per_bs=[30.0, -10.0, 10.0, 0.0], haps_sinr_db=10.0, node_loads=[5, 0, 0, 0, 1])] * 3
    s, _ = tele_inputs(
        ObservationBatch.of(o, hints),
        np.full((3, 4), 5000.0),
        np.array([False, False, True]),
        n_bs=b,
        rpm_max=10000.0,
        airspace_m=(1000.0, 1000.0, 300.0),
        quota_per_node=5,
    )
    assert s.shape == (3, tele_state_dim(b)) == (3, 37)
    np.testing.assert_allclose(s[0, 0:3], [0.5, 0.25, 0.5])
    assert s[0, 3] == 1.0 and s[0, 12] == 0.5 and s[0, 16] == 0.5 and s[0, 17] == 0.5
    onehot = s[:, 19 : 19 + b + 2]
    assert onehot.argmax(axis=1).tolist() == [2, 4, 5] and onehot.sum() == 3
    assert s[2, 16] == 0.0  # outage: no SINR
    base = 19 + b + 2
    np.testing.assert_allclose(s[0, base : base + b], [1.0, 0.0, 0.5, 0.25])
    assert s[0, base + 4] == 0.5 and s[0, base + 5] == 1.0 and s[0, base + 9] == 0.2
    assert s[:, -2].tolist() == [0, 0, 1] and s[:, -1].tolist() == [1, 1, 1]
    no_hints, _ = tele_inputs(
        ObservationBatch.of(o),
        np.zeros((3, 4)),
        np.zeros(3, bool),
        n_bs=b,
        rpm_max=1.0,
        airspace_m=(1.0, 1.0, 1.0),
        quota_per_node=5,
    )
    assert no_hints[:, -1].sum() == 0


def test_mask_and_decode():
    batch = ObservationBatch.of([obs(1, uav=0), obs(-1, uav=1), obs(None, uav=2)])
    _, m = tele_inputs(
        batch,
        np.zeros((3, 4)),
        np.array([False, False, True]),
        n_bs=4,
        rpm_max=1.0,
        airspace_m=(1.0, 1.0, 1.0),
        quota_per_node=1,
    )
    assert m.shape == (3, n_tele_actions(4))
    assert m[0].tolist() == [True, True, False, True, True, True]  # no HO to its own BS 1
    assert m[1].tolist() == [True] * 5 + [False]  # on the HAPS: no request
    assert m[2].tolist() == [True] * 5 + [False]  # offloaded: no request
    acts = decode_actions(np.array([0, 3, 5]), 4)
    assert [a.kind for a in acts] == [TeleKind.stay, TeleKind.handover, TeleKind.request_haps]
    assert acts[1].target_bs == 2


def test_hint_sinr_cuts_and_pads_rows_that_disagree_with_b():
    from skylane.uav_agent.tele_state import hint_sinr

    o = [obs(0, uav=0), obs(1, uav=1)]

    def best(*rows):
        return hint_sinr(ObservationBatch.of(o, [TeleHints(best_sinr_db_per_bs=list(r)) for r in rows]), 3)

    np.testing.assert_array_equal(best([1.0, 2.0, 3.0], [4.0, 5.0, 6.0]), [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(best([1.0, 2.0, 3.0, 9.0], [4.0, 5.0, 6.0, 9.0]), [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(best([1.0], [4.0]), [[1, -40, -40], [4, -40, -40]])
    with pytest.raises(ValidationError, match="best_sinr_db_per_bs"):  # ragged rows: refused by the contract
        best([1.0], [4.0, 5.0, 6.0, 7.0])
    np.testing.assert_array_equal(best([], []), [[-40, -40, -40]] * 2)
