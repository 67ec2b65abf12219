"""The bus's codec (skylane.bus.codec): per-tick messages written by orjson are pydantic's bytes, exactly."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.bus.codec import decode, encode
from skylane.channel.model import ChannelModel
from skylane.schemas import (
    ActionBatch,
    ChannelConfig,
    ChannelStepRequest,
    Denial,
    DenialReason,
    ObservationBatch,
    TeleAction,
    TeleKind,
    nodes,
)
from skylane.schemas.columns import column_fields

M = 12


def _messages() -> list:
    rng = np.random.default_rng(3)
    pos = rng.uniform((0, 0, 120), (1000, 1000, 250), (M, 3))
    channel = ChannelModel(ChannelConfig(), M, seed=1)
    channel.step(pos)
    tele = [TeleAction(kind=TeleKind.handover, target_bs=1) if i % 5 == 0 else TeleAction() for i in range(M)]
    channel.step(pos, tele)
    net = channel.to_message("ep-1", 2)
    net = net.model_copy(update={"denials": [Denial(uav_id=0, requested=nodes.HAPS, reason=DenialReason.quota_full)]})
    kind = np.array([t.codes[0] for t in tele], dtype=np.int8)
    target = np.array([t.codes[1] for t in tele])
    step = ChannelStepRequest(episode_id="ep-1", tick=2, positions_m=pos, tele_kind=kind, tele_target=target)
    act = ActionBatch(
        episode_id="ep-1", tick=2, uav_ids=list(range(M)), rpm=rng.uniform(4000, 6000, (M, 4)), tele_kind=kind,
        tele_target=target, outcomes={"rule": 3}, decision_latency_s=0.0123456789,
    )  # fmt: skip
    n = 3
    obs = ObservationBatch(
        episode_id="ep-1", tick=2, uav_ids=[0, 4, 7], position_m=pos[:n], velocity_mps=rng.normal(size=(n, 3)),
        euler_rad=rng.normal(size=(n, 3)) * 0.1, angular_velocity_radps=rng.normal(size=(n, 3)),
        rpm=rng.uniform(4000, 6000, (n, 4)), target_m=pos[n : 2 * n], neighbour_offsets=np.array([0, 1, 1, 2]),
        neighbour_ids=np.array([4, 0]), neighbour_rel_position_m=rng.normal(size=(2, 3)) * 1e3,
        neighbour_rel_velocity_mps=rng.normal(size=(2, 3)), serving_node=np.array([0, nodes.HAPS, nodes.NO_NODE]),
        serving_distance_m=np.array([250.5, 2.0e4, np.nan]), sinr_db=np.array([3.25, -1e-7, np.nan]),
        rate_bps=np.array([2.1e7, 1.8e7, np.nan]), weighted_rate_bps=np.array([2.1e7, 9.0e6, np.nan]),
        haps_directive=[None, "offload", None], last_reward=rng.normal(size=(n, 4)),
        best_sinr_db_per_bs=rng.normal(size=(n, 5)) * 10, haps_sinr_db=np.array([1.0, np.nan, 3.0]),
        node_loads=np.array([1, 0, 2, 0, 0, 1]), final_uav_ids=[9], final_rewards=np.array([[0.5, 1.0, 0.0, -1.0]]),
    )  # fmt: skip
    return [step, net, obs, act]


@pytest.mark.parametrize("msg", _messages(), ids=lambda m: type(m).__name__)
def test_per_tick_messages_encode_to_pydantics_bytes_and_back(msg) -> None:
    assert column_fields(type(msg)), "a per-tick message has array columns"
    raw = encode(msg)
    assert raw == msg.model_dump_json().encode()
    assert decode(type(msg), raw) == msg


def test_arrays_orjson_would_write_otherwise_still_give_pydantics_bytes() -> None:
    """Unvalidated messages (``build``) may hold views, float32 or NaN in a column without nulls: the bytes
    stay those of ``model_dump_json`` (float32 as its float64 value, NaN as null)."""
    rpm = np.arange(24.0).reshape(3, 8)[:, ::2]  # not C-contiguous
    assert not rpm.flags.c_contiguous
    msg = ActionBatch.build(
        schema_version="2.0", episode_id="e", tick=1, uav_ids=[0, 1, 2], rpm=rpm,
        tele_kind=np.zeros(3, dtype=np.int8), tele_target=np.array([-2, -2, -2]), directives=[], reflections=[],
        exchanges=[], outcomes={}, memory_unavailable=0, decision_latency_s=0.0,
    )  # fmt: skip
    assert encode(msg) == msg.model_dump_json().encode()
    step = ChannelStepRequest.build(episode_id="e", tick=1, positions_m=np.array([[0.1, np.nan, 3.0]], np.float32))
    assert encode(step) == step.model_dump_json().encode()
    assert b"null" in encode(step) and b"0.10000000149011612" in encode(step)


def test_messages_without_columns_use_pydantic_unchanged() -> None:
    msg = TeleAction(kind="handover", target_bs=2)
    assert not column_fields(TeleAction)
    assert encode(msg) == msg.model_dump_json().encode()


def test_a_bad_payload_names_the_model_and_the_field() -> None:
    raw = encode(_messages()[3]).replace(b'"tele_kind":[1,', b'"tele_kind":[7,')
    with pytest.raises(ValueError, match=r"invalid ActionBatch: tele_kind"):
        decode(ActionBatch, raw)
