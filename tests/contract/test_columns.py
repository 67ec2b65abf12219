"""Array columns of the per-tick messages (skylane.schemas.columns) and the node codes (skylane.schemas.nodes)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from pydantic import ValidationError

from skylane.schemas import ActionBatch, ChannelStepRequest, NetworkState, ObservationBatch, TeleAction, export, nodes
from skylane.schemas.network import TELE_HANDOVER, TELE_REQUEST_HAPS, TELE_STAY

ROOT = Path(__file__).resolve().parents[2]
EPT = {"episode_id": "ep-1", "tick": 7}


def _net(**over) -> dict:
    m = 3
    base = {
        **EPT,
        "serving_node": np.array([0, nodes.HAPS, nodes.NO_NODE]),
        "serving_distance_m": np.array([250.0, 20000.0, np.nan]),
        "sinr_db": np.array([3.2, 9.1, np.nan]),
        "rate_bps": np.array([2.1e7, 1.8e7, 0.0]),
        "weighted_rate_bps": np.array([2.1e7, 9.0e6, 0.0]),
        "handover": np.array([False, True, False]),
        "handover_count": np.array([0, 1, 0]),
        "loads": np.array([1, 0, 1]),
        "haps_load_bps": 1.8e7,
        "haps_capacity_bps": 1e8,
        "outage": np.array([2]),
        "best_sinr_db_per_bs": np.zeros((m, 2)),
        "haps_sinr_db": np.array([1.0, 2.0, 3.0]),
    }
    return {**base, **over}


def _schema(name: str) -> dict:
    return json.loads((export.DEFAULT_DIR / f"{name}.json").read_text())


def test_arrays_of_the_right_dtype_are_taken_by_reference() -> None:
    data = _net()
    msg = NetworkState.model_validate(data)
    for name in ("serving_node", "sinr_db", "rate_bps", "handover", "best_sinr_db_per_bs"):
        assert getattr(msg, name) is data[name], name


def test_json_round_trip_writes_nan_as_null_and_reads_it_back() -> None:
    msg = NetworkState.model_validate(_net())
    wire = json.loads(msg.model_dump_json())
    assert wire["sinr_db"] == [3.2, 9.1, None] and wire["serving_node"] == [0, nodes.HAPS, nodes.NO_NODE]
    assert wire["schema_version"] == "2.0"
    back = NetworkState.model_validate_json(msg.model_dump_json())
    assert back == msg
    assert back.sinr_db.dtype == np.float64 and np.isnan(back.sinr_db[2])
    assert back.serving_node.dtype == np.int64 and back.handover.dtype == bool
    assert back.best_sinr_db_per_bs.shape == (3, 2)
    jsonschema.validate(wire, _schema("NetworkState"))


def test_a_non_python_reader_can_validate_every_per_tick_message_on_the_wire() -> None:
    """What the bus sends (pydantic's JSON) validates against the exported schema with jsonschema."""
    from skylane.bus.session import encode

    obs = ObservationBatch.model_validate(
        {
            **EPT,
            "uav_ids": [3],
            "position_m": np.array([[1.0, 2.0, 150.0]]),
            "velocity_mps": np.zeros((1, 3)),
            "euler_rad": np.zeros((1, 3)),
            "angular_velocity_radps": np.zeros((1, 3)),
            "rpm": np.full((1, 4), 7000.0),
            "target_m": np.array([[900.0, 100.0, 200.0]]),
            "neighbour_offsets": np.array([0, 0]),
            "serving_node": np.array([nodes.NO_NODE]),
            "serving_distance_m": np.array([np.nan]),
            "sinr_db": np.array([np.nan]),
            "rate_bps": np.array([np.nan]),
            "weighted_rate_bps": np.array([np.nan]),
            "last_reward": np.array([[0.1, 1.0, 0.0, 0.0]]),
        }
    )
    act = ActionBatch.model_validate(
        {
            **EPT,
            "uav_ids": [3, 4, 5],
            "rpm": np.full((3, 4), 7000.0),
            "tele_kind": np.array([TELE_STAY, TELE_HANDOVER, TELE_REQUEST_HAPS], dtype=np.int8),
            "tele_target": np.array([nodes.NO_NODE, 2, nodes.NO_NODE]),
        }
    )
    step = ChannelStepRequest(**EPT, positions_m=np.array([[1.0, 2.0, 150.0]]), active=np.array([True]))
    for msg in (NetworkState.model_validate(_net()), obs, act, step):
        wire = json.loads(encode(msg))
        jsonschema.validate(wire, _schema(type(msg).__name__))
        assert type(msg).model_validate_json(encode(msg)) == msg
    assert obs.observation(0).serving_node is None and obs.observation(0).sinr_db is None
    assert [t.model_dump(exclude_defaults=True) for t in act.tele] == [
        {},
        {"kind": "handover", "target_bs": 2},
        {"kind": "request_haps"},
    ]


def test_tele_codes_round_trip_through_the_object_form() -> None:
    for t in (TeleAction(), TeleAction(kind="handover", target_bs=3), TeleAction(kind="request_haps")):
        assert TeleAction.of_codes(*t.codes) == t


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("serving_node", [0.5, 1.0, 2.0]),  # float into an int column: refused, not truncated
        ("serving_node", [0, -1, -3]),  # below NO_NODE
        ("rate_bps", [1.0, float("nan"), 0.0]),  # NaN where the column has no nulls
        ("sinr_db", [1.0, float("inf"), None]),
        ("handover", [1, 0, 0]),  # ints are not bools
        ("best_sinr_db_per_bs", [[1.0], [1.0, 2.0], [1.0]]),  # ragged
        ("best_sinr_db_per_bs", [1.0, 2.0, 3.0]),  # a 1-D column where rows are needed
        ("loads", [1, -1, 0]),
    ],
)
def test_bad_columns_are_refused_naming_the_field(field: str, value: list) -> None:
    with pytest.raises(ValidationError, match=field):
        NetworkState.model_validate(_net(**{field: value}))


def test_empty_fixed_width_columns_keep_their_width() -> None:
    act = ActionBatch(**EPT, uav_ids=[], rpm=[], tele_kind=[], tele_target=[])
    assert act.rpm.shape == (0, 4) and act.tele_kind.dtype == np.int8
    assert ActionBatch.model_validate_json(act.model_dump_json()) == act
    net = NetworkState.model_validate(_net(best_sinr_db_per_bs=np.zeros((0, 4)), **{
        k: [] for k in ("serving_node", "serving_distance_m", "sinr_db", "rate_bps", "weighted_rate_bps", "handover",
                        "handover_count", "haps_sinr_db")}))  # fmt: skip
    assert NetworkState.model_validate_json(net.model_dump_json()).best_sinr_db_per_bs.shape == (0, 0)


def test_node_code_conversions() -> None:
    codes = np.array([0, 3, nodes.HAPS, nodes.NO_NODE])
    slots = nodes.to_slots(codes, 4)
    assert slots.tolist() == [0, 3, nodes.haps_slot(4), nodes.NO_NODE]
    assert nodes.to_codes(slots, 4).tolist() == codes.tolist()
    assert [nodes.node_label(c) for c in (2, nodes.HAPS, nodes.NO_NODE, None)] == ["bs2", "haps", "none", "none"]


#: Production code: every package of the project (tests and benchmarks may spell codes out in fixtures).
_PRODUCTION = [ROOT / "schemas", ROOT / "libs", ROOT / "services"]
#: A module-level constant for a node code (the names the project used before skylane.schemas.nodes).
_DEFINES = re.compile(
    r"^\s*(HAPS_NODE(_ID)?|NO_NODE|NONE|HAPS|NODE_NONE|NO_SERVING)\w*\s*(,\s*\w+\s*)*=\s*-\s*\d", re.M
)
#: A node compared with a literal code instead of the named constant.
_LITERAL = re.compile(r"\b(node|nodes|serving\w*|srv|idx|requested)\b\s*[!=]=\s*-\s*[12]\b")


def test_the_node_codes_have_one_home() -> None:
    offenders = []
    for top in _PRODUCTION:
        for path in top.rglob("*.py"):
            if path.name == "nodes.py" and path.parent.name == "schemas":
                continue
            text = path.read_text()
            for rx in (_DEFINES, _LITERAL):
                offenders += [f"{path.relative_to(ROOT)}: {m.group(0).strip()}" for m in rx.finditer(text)]
    assert not offenders, "node codes belong to skylane.schemas.nodes (HAPS, NO_NODE): " + "; ".join(offenders)


def test_build_is_model_construct_without_its_overhead() -> None:
    full = {**_net(), "schema_version": "2.0", "offloaded": np.zeros(0, dtype=np.int64), "denials": [],
            "over_quota": 0, "serving_sector": None}  # fmt: skip
    assert full.keys() == NetworkState.model_fields.keys()
    fast = NetworkState.build(**full)
    assert fast == NetworkState.model_construct(**full) == NetworkState.model_validate(full)
    assert fast.model_dump_json() == NetworkState.model_validate(full).model_dump_json()
    part = ChannelStepRequest.build(episode_id="e", tick=1, positions_m=np.zeros((2, 3)))  # defaults filled
    assert part.schema_version == "2.0" and part.tele_kind is None and part.active is None


def test_build_with_fields_left_out_is_model_construct() -> None:
    """Fields left out take their defaults (a factory's a new object per message), in field order, and only the
    given ones count as set: what model_construct gives, without falling back to it."""
    tele = {"tele_kind": np.zeros(1, dtype=np.int8), "tele_target": np.full(1, nodes.NO_NODE)}
    given = {"episode_id": "e", "tick": 3, "uav_ids": [0], "rpm": np.zeros((1, 4)), **tele}
    fast, slow = ActionBatch.build(**given), ActionBatch.model_construct(**given)
    assert fast == slow and list(fast.__dict__) == list(slow.__dict__) == list(ActionBatch.model_fields)
    assert fast.model_fields_set == slow.model_fields_set == set(given)
    assert fast.memory_unavailable == 0 and fast.directives == []
    assert fast.directives is not ActionBatch.build(**given).directives
    assert ActionBatch.model_validate(fast.model_dump()) == fast
    with pytest.raises(AttributeError):
        _ = ActionBatch.build(**given, not_a_field=1).not_a_field  # an unknown name: model_construct's behaviour
