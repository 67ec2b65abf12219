"""Bounded rejection counts and the encoding check (issue 18, item 7)."""

from __future__ import annotations

import json

import pytest
import zenoh

from skylane.bus import decode
from skylane.bus.stats import MAX_KEYS, OTHER_KEYS, BusStats
from skylane.schemas import EpisodeStop


def test_rejections_on_thousands_of_keys_keep_the_report_small() -> None:
    stats = BusStats()
    for i in range(5000):
        stats.reject(f"skylane/ep/e{i}/channel/step" + "x" * 500, "invalid")
    snap = stats.snapshot()
    assert snap["rejected"] == 5000 and sum(snap["rejected_by_key"].values()) == 5000
    assert len(snap["rejected_by_key"]) == MAX_KEYS + 1 and snap["rejected_by_key"][OTHER_KEYS] == 5000 - MAX_KEYS
    assert len(json.dumps(snap)) < 10_000


@pytest.mark.parametrize("encoding", ["text/plain", "zenoh/bytes", "application/octet-stream", "text/json"])
def test_a_valid_body_under_another_encoding_is_refused(encoding: str) -> None:
    body = EpisodeStop(episode_id="e").model_dump_json().encode()
    with pytest.raises(ValueError, match="is not application/json"):
        decode(EpisodeStop, body, zenoh.Encoding(encoding))
    assert decode(EpisodeStop, body, zenoh.Encoding("application/json")).episode_id == "e"
    assert decode(EpisodeStop, body, zenoh.Encoding.APPLICATION_JSON.with_schema("EpisodeStop")).episode_id == "e"
    with pytest.raises(ValueError, match="expected schema EpisodeStop"):
        decode(EpisodeStop, body, zenoh.Encoding.APPLICATION_JSON.with_schema("EpisodeStart"))
