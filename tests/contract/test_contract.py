"""The message contract: JSON round trips, the exported JSON Schema, stale-file detection.

Every model in the registry needs a realistic example below; a new message without one fails
``test_every_message_has_an_example`` so the contract cannot grow untested.
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
from pydantic import BaseModel, ValidationError

from skylane.schemas import SCHEMA_VERSION, TICK_SCHEMA_VERSION, TickColumns, export, keys
from skylane.schemas.registry import message_models

EP = {"episode_id": "ep-1"}
EPT = {"episode_id": "ep-1", "tick": 100}
KIN = {
    "position_m": [10.0, 20.0, 150.0],
    "velocity_mps": [12.0, 0.5, -0.1],
    "euler_rad": [0.01, -0.02, 0.3],
    "angular_velocity_radps": [0.0, 0.01, 0.0],
    "rpm": [7000.0, 7010.0, 6990.0, 7005.0],
}
DRONE = {
    "name": "quad-1.5kg",
    "mass_kg": 1.5,
    "arm_length_m": 0.225,
    "inertia_kgm2": [0.029, 0.029, 0.055],
    "kf_n_per_rpm2": 1.2e-7,
    "km_nm_per_rpm2": 2.0e-9,
    "prop_radius_m": 0.127,
    "rpm_min": 0.0,
    "rpm_max": 12000.0,
    "drag_coeff_n_s_per_m": [0.2, 0.2, 0.3],
    "ground_effect_coeff": 11.37,
}
OBS = {**EPT, "uav_id": 3, **KIN, "target_m": [900.0, 100.0, 200.0], "serving_node": -1, "sinr_db": 8.5}
BATCH = {
    **EPT,
    "uav_ids": [3, 4],
    **{k: [v, v] for k, v in KIN.items()},
    "target_m": [[900.0, 100.0, 200.0], [900.0, 140.0, 200.0]],
    "neighbour_offsets": [0, 1, 2],
    "neighbour_ids": [4, 3],
    "neighbour_rel_position_m": [[0.0, 40.0, 0.0], [0.0, -40.0, 0.0]],
    "neighbour_rel_velocity_mps": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
    "serving_node": [-1, -2],
    "serving_distance_m": [20000.0, None],
    "sinr_db": [8.5, None],
    "rate_bps": [1.2e7, None],
    "weighted_rate_bps": [6e6, None],
    "haps_directive": ["offload", None],
    "llm_tick": True,
    "best_sinr_db_per_bs": [[1.0, 2.0, 3.0, 4.0], [0.5, 0.1, -3.0, 2.0]],
    "haps_sinr_db": [8.5, 7.9],
    "node_loads": [1, 0, 0, 0, 1],
}
META = {
    **EPT,
    "load_bps": 9.2e7,
    "capacity_bps": 1e8,
    "capacity_remaining_bps": 8e6,
    "haps_users": [{"uav_id": 1, "distance_m": 20001.0, "weighted_rate_bps": 1.8e7, "rate_bps": 1.9e7}],
    "distances_m": [20001.0, 20003.0],
    "n_uavs": 2,
}
NET = {
    **EPT,
    "serving_node": [0, -1, -2],
    "serving_distance_m": [250.0, 20000.0, None],
    "sinr_db": [3.2, 9.1, None],
    "rate_bps": [2.1e7, 1.8e7, 0.0],
    "weighted_rate_bps": [2.1e7, 9.0e6, 0.0],
    "handover": [False, True, False],
    "handover_count": [0, 1, 0],
    "loads": [1, 0, 0, 0, 1],
    "haps_load_bps": 1.8e7,
    "haps_capacity_bps": 1e8,
    "outage": [2],
    "denials": [{"uav_id": 2, "requested": 0, "reason": "quota_full"}],
}
REC = {"embedding": [0.1, 0.2, 0.3], "observation": "signal weak", "action": "cruise", "reward": [0.1, 5.0, 0.0, 0.0]}
HEALTH = {
    "service": "sim",
    "instance": "sim-0",
    "version": "0.1.0",
    "uptime_s": 3.5,
    "pid": 1234,
    "messages_in": 10,
    "messages_out": 12,
    "rejected": 1,
    "errors": 0,
}

EXAMPLES: dict[str, dict] = {
    "ActionBatch": {
        **EPT,
        "uav_ids": [3, 4],
        "rpm": [KIN["rpm"], KIN["rpm"]],
        "tele_kind": [0, 1],
        "tele_target": [-2, 1],
        "directives": [{"uav_id": 4, "directive": {"maneuver": "climb", "altitude_change_m": 10.0}}],
    },
    "AgentAssignment": {
        **EPT,
        "host_id": "uav-agent-0",
        "uav_ids": [0, 1],
        "drone": DRONE,
        "targets_m": [[900.0, 100.0, 200.0], [800.0, 900.0, 150.0]],
        "n_bs": 4,
        "scenario": {"n_uavs": 2},
    },
    "ChannelInfo": {
        **EP,
        "tick": 0,
        "bs_positions_m": [[250.0, 250.0, 25.0]],
        "bs_sector_azimuth_deg": [[0.0, 120.0, 240.0]],
        "haps_position_m": [500.0, 500.0, 20000.0],
        "haps_capacity_bps": 1e8,
        "quota_per_node": 5,
    },
    "ChannelReset": {**EP, "tick": 0, "n_uavs": 10, "seed": 3},
    "ChannelStepRequest": {
        **EPT,
        "positions_m": [[1.0, 2.0, 150.0], [3.0, 4.0, 200.0]],
        "tele_kind": [0, 1],
        "tele_target": [-2, 2],
        "active": [True, True],
    },
    "DroneModel": DRONE,
    "EpisodeAck": {"episode_id": "ep-1", "accepted": True},
    "EpisodeQuery": EP,
    "EpisodeStart": {**EP, "scenario": {"n_uavs": 5, "seed": 1, "duration_s": 10}},
    "EpisodeStatus": {**EP, "state": "running", "tick": 20, "total_ticks": 1200},
    "EpisodeStop": EP,
    "HapsDecision": {"action": "offload", "uav_ids": [1]},
    "HapsDirective": {**EPT, "action": "recall", "uav_ids": [4, 5]},
    "HapsMetaObservation": META,
    "HealthQuery": {},
    "HealthReport": HEALTH,
    "LlmExchange": {
        **EPT,
        "tier": "uav",
        "agent_id": "uav-3",
        "backend": "openai",
        "model": "gemma3-270m",
        "prompt": "You are ...",
        "answer": '{"maneuver": "cruise"}',
        "outcome": "valid",
        "latency_s": 3.1,
    },
    "MemoryInsert": {"pool": "uav-3", "records": [REC]},
    "MemoryInsertReply": {"pool": "uav-3", "inserted": 1, "count": 42},
    "MemoryInsertBatch": {"items": [{"pool": "uav-3", "records": [REC]}, {"pool": "uav-4", "records": [REC, REC]}]},
    "MemoryInsertBatchReply": {"items": [{"pool": "uav-3", "inserted": 1, "count": 42}]},
    "MemoryQueryBatch": {
        "items": [{"pool": "uav-3", "embedding": [0.1, 0.2, 0.3]}, {"pool": "haps", "embedding": [0.5]}]
    },
    "MemoryResultBatch": {
        "results": [
            {"pool": "uav-3", "hits": [{"distance": 0.4, "record": REC}]},
            {"pool": "haps", "error": "pool 'haps' holds embeddings of dimension 12, got 1"},
        ]
    },
    "MemoryPoolReply": {"pool": "uav-3", "count": 42},
    "MemoryPoolRequest": {"pool": "haps"},
    "MemoryQuery": {"pool": "uav-3", "embedding": [0.1, 0.2, 0.3], "k": 5},
    "MemoryResult": {"pool": "uav-3", "hits": [{"distance": 0.4, "record": REC}]},
    "NetworkState": NET,
    "ObservationBatch": BATCH,
    "Reflection": {
        **EPT,
        "tier": "uav",
        "agent_id": "uav-3",
        "scalar_reward": -101.0,
        "note": "Neighbour closed in from the left; climb earlier.",
    },
    "RewardVector": {"r_tran": -0.4, "r_tele": 12.5, "neg_c_safe": -100.0, "neg_c_ho": 0.0},
    "ScenarioConfig": {"name": "test", "n_uavs": 7, "seed": 2, "duration_s": 5, "haps": {"enabled": False}},
    "SemanticDirective": {"maneuver": "lane_change_left", "speed_mps": 12.0, "lane_offset_m": 10.0},
    "TeleAction": {"kind": "handover", "target_bs": 1},
    "TickRequest": EPT,
    "UavAction": {**EPT, "uav_id": 3, "rpm": KIN["rpm"], "tele": {"kind": "request_haps"}},
    "UavObservation": OBS,
    "WorldState": {
        **EPT,
        "sim_time_s": 5.0,
        "uavs": [KIN],
        "targets_m": [[900.0, 100.0, 200.0]],
        "active": [True],
    },
}

#: One malformed variant per model kind that must be refused by both pydantic and the JSON Schema.
MALFORMED: list[tuple[str, dict]] = [
    ("ObservationBatch", {**BATCH, "position_m": [[1.0, 2.0], [1.0, 2.0, 3.0]]}),  # a 2-vector
    ("ObservationBatch", {**BATCH, "serving_node": [0.5, -1]}),  # a float in an int column
    ("NetworkState", {**NET, "sinr_db": [3.2, "x", None]}),  # not a number
    ("NetworkState", {**NET, "rate_bps": [2.1e7, None, 0.0]}),  # null in a column that has no nulls
    ("ChannelStepRequest", {**EPT, "positions_m": [[1.0, 2.0, 150.0]], "tele_kind": [3], "tele_target": [-2]}),
    ("UavObservation", {**OBS, "position_m": [1.0, 2.0]}),  # wrong length
    ("UavObservation", {**OBS, "tick": -1}),  # negative tick
    ("UavObservation", {**OBS, "extra_field": 1}),  # unknown field
    ("UavAction", {**EPT, "uav_id": 3, "rpm": "fast"}),  # wrong type
    ("HapsDirective", {**EPT, "action": "explode", "uav_ids": []}),  # unknown enum value
    ("TeleAction", {"kind": "teleport"}),
    ("EpisodeStart", {"episode_id": "bad/id", "scenario": {}}),  # '/' not allowed in a key segment
    ("MemoryQuery", {"pool": "uav-3", "embedding": [0.1], "k": 0}),  # K ≤ 0
    ("HealthReport", {**HEALTH, "rejected": -1}),
    ("ScenarioConfig", {"n_uavs": 0}),
]

#: Semantic rules a JSON Schema cannot express; pydantic refuses them (clients see an error reply).
PYDANTIC_ONLY: list[tuple[str, dict]] = [
    ("ObservationBatch", {**BATCH, "sinr_db": [8.5]}),  # a column one row short
    ("ObservationBatch", {**BATCH, "neighbour_offsets": [0, 2, 1]}),  # offsets must rise
    ("NetworkState", {**NET, "handover": [False, True]}),  # a column one row short
    ("ActionBatch", {**EXAMPLES["ActionBatch"], "tele_target": [-2, -2]}),  # a handover without its BS
    ("TeleAction", {"kind": "handover"}),  # HO needs a target BS
    ("HapsDirective", {**EPT, "action": "idle", "uav_ids": [1]}),
    ("ScenarioConfig", {"duration_s": 0.07}),  # not a whole number of 0.05 s ticks
]


def _schema(name: str) -> dict:
    return json.loads((export.DEFAULT_DIR / f"{name}.json").read_text())


def test_every_message_has_an_example() -> None:
    missing = sorted(set(message_models()) - set(EXAMPLES))
    assert not missing, f"add an example for each new message to tests/contract/test_contract.py: {missing}"


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_round_trip_through_json(name: str) -> None:
    model: type[BaseModel] = message_models()[name]
    msg = model.model_validate(EXAMPLES[name])
    again = model.model_validate_json(msg.model_dump_json())
    assert again == msg
    assert again.model_dump_json() == msg.model_dump_json()


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_json_schema_accepts_real_messages(name: str) -> None:
    msg = message_models()[name].model_validate(EXAMPLES[name])
    jsonschema.validate(json.loads(msg.model_dump_json()), _schema(name))


@pytest.mark.parametrize(("name", "payload"), MALFORMED)
def test_malformed_refused_by_model_and_schema(name: str, payload: dict) -> None:
    with pytest.raises(ValidationError):
        message_models()[name].model_validate(payload)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(payload, _schema(name))


@pytest.mark.parametrize(("name", "payload"), PYDANTIC_ONLY)
def test_semantic_rules_refused(name: str, payload: dict) -> None:
    with pytest.raises(ValidationError):
        message_models()[name].model_validate(payload)


def test_non_finite_floats_refused() -> None:
    from skylane.schemas import UavObservation

    with pytest.raises(ValidationError):
        UavObservation.model_validate({**OBS, "sinr_db": float("nan")})


def test_every_message_carries_the_schema_version() -> None:
    from skylane.schemas import Message

    for name, model in message_models().items():
        if issubclass(model, Message):
            want = TICK_SCHEMA_VERSION if issubclass(model, TickColumns) else SCHEMA_VERSION
            assert _schema(name)["properties"]["schema_version"]["const"] == want, name
    assert TICK_SCHEMA_VERSION == "2.0" and {
        m.__name__ for m in message_models().values() if issubclass(m, TickColumns)
    } == {
        "ActionBatch",
        "ChannelStepRequest",
        "NetworkState",
        "ObservationBatch",
    }


def test_checked_in_schemas_are_fresh() -> None:
    assert export.stale_files() == [], "schemas/json is stale: run `make schemas`"


def test_stale_files_are_detected(tmp_path: Path) -> None:
    assert export.main(["--out", str(tmp_path)]) == 0
    assert export.stale_files(tmp_path) == []
    victim = tmp_path / "UavObservation.json"
    victim.write_text(victim.read_text().replace('"uav_id"', '"uav_number"'))
    (tmp_path / "Gone.json").write_text("{}")
    (tmp_path / "NetworkState.json").unlink()
    assert export.stale_files(tmp_path) == ["Gone.json", "NetworkState.json", "UavObservation.json"]
    assert export.main(["--out", str(tmp_path), "--check"]) == 1


def test_key_catalogue_refuses_unsafe_segments() -> None:
    assert keys.host("ep-1", "h-0", "act") == "skylane/ep/ep-1/host/h-0/act"
    assert keys.episode_of(keys.net("ep-1")) == "ep-1"
    assert keys.parse_alive(keys.alive("sim", "sim-0")) == ("sim", "sim-0")
    for bad in ("a/b", "a*", "$x", ""):
        with pytest.raises(ValueError):
            keys.status(bad)
