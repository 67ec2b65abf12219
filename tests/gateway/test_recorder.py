"""The recorder logs an episode from the bus into an .rrd that we read back with rr.chunk.RrdReader."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import rerun as rr
from gw_helpers import free_port, small_scenario
from sim_double import SWITCH_TICKS

from skylane.bus import Bus
from skylane.gateway.recorder import EpisodeRecorder, node_colors
from skylane.schemas import EpisodeAck, EpisodeStart, keys


def entity_batches(path: Path, entity: str):
    reader = rr.chunk.RrdReader(str(path))
    return [c.to_record_batch() for c in reader.stream().filter(content=entity).to_chunks() if c.entity_path == entity]


def column(path: Path, entity: str, name: str) -> list:
    out: list = []
    for rb in entity_batches(path, entity):
        if name in rb.schema.names:
            out.extend(rb.column(name).to_pylist())
    return out


def texts(path: Path, entity: str) -> list[str]:
    return [t for row in column(path, entity, "TextLog:text") for t in row]


def run_recorded_episode(client_bus: Bus, tmp_path: Path, grpc_port: int | None = None, n_uavs: int = 4):
    sc = small_scenario(n_uavs=n_uavs, duration_s=3.0)
    rrd = tmp_path / "ep1" / "recording.rrd"
    rec = EpisodeRecorder(client_bus, "ep1", rrd, grpc_port=grpc_port, scenario=sc).start()
    ack = client_bus.request(
        keys.ctl("start"), EpisodeStart(episode_id="ep1", scenario=sc, runs_dir=str(tmp_path)), EpisodeAck
    )
    assert ack.accepted, ack.detail
    assert rec.wait_finished(30), "no final EpisodeStatus reached the recorder"
    rec.close()
    return sc, rrd, rec


def test_recording_holds_the_episode(sim, client_bus, tmp_path):
    rr.set_strict_mode(True)
    sc, rrd, rec = run_recorded_episode(client_bus, tmp_path)
    assert rec.errors == 0
    reader = rr.chunk.RrdReader(str(rrd))
    (entry,) = reader.recordings()
    assert (entry.application_id, entry.recording_id) == ("skylane", "ep1")
    schema = str(reader.store().schema())
    for entity in (
        "/world/uavs:Points3D:positions",
        "/world/uavs:Points3D:labels",
        "/world/trajectories:LineStrips3D:strips",
        "/world/associations:LineStrips3D:strips",
        "/world/bs:Cylinders3D:centers",
        "/world/haps:Points3D:positions",
        "/world/no_fly:Cylinders3D:radii",
        "/metrics/rate_mbps:Scalars:scalars",
        "/metrics/sinr_db:Scalars:scalars",
        "/metrics/haps_load_mbps:Scalars:scalars",
        "/metrics/episode/r_tran:Scalars:scalars",
        "/events/handover:TextLog:text",
        "/events/haps:TextLog:text",
        "/events/reflection:TextLog:text",
        "/events/llm:TextLog:text",
        "/events/status:TextLog:text",
    ):
        assert entity in schema, f"{entity} missing from the recording"
    ticks = column(rrd, "/world/uavs", "tick")
    assert sorted(ticks) == list(range(sc.n_ticks)), "one UAV position frame per tick"
    labels = column(rrd, "/world/uavs", "Points3D:labels")[0]
    assert labels == [f"uav {i}" for i in range(sc.n_uavs)]
    # Every UAV switches node twice (BS → HAPS → BS): 2·M handover lines.
    handovers = texts(rrd, "/events/handover")
    assert len(handovers) == len(SWITCH_TICKS) * sc.n_uavs
    assert any("BS 0 → HAPS" in t for t in handovers) and any("HAPS → BS 1" in t for t in handovers)
    rates = column(rrd, "/metrics/rate_mbps", "Scalars:scalars")
    assert len(rates) == sc.n_ticks and np.allclose(rates[0], [5.0, 5.1, 5.2, 5.3])
    llm = texts(rrd, "/events/llm")
    assert "PROMPT:" in llm[0] and '"maneuver": "cruise"' in llm[0]
    # ticks.csv (written by the sim beside the recording) is added as per-tick series when it closes.
    per_tick = column(rrd, "/metrics/ticks/mean_rate_bps", "Scalars:scalars")
    assert len(per_tick) == sc.n_ticks and per_tick[0] == [5.15e6]
    assert column(rrd, "/metrics/ticks/mean_rate_bps", "tick") == list(range(sc.n_ticks))
    status = texts(rrd, "/events/status")
    assert any("completed" in s for s in status)
    # Association colours follow the serving node: HAPS orange in the middle phase.
    assoc_colors = column(rrd, "/world/associations", "LineStrips3D:colors")
    assoc_ticks = column(rrd, "/world/associations", "tick")
    mid = assoc_colors[assoc_ticks.index(SWITCH_TICKS[0] + 1)]
    assert mid == [int.from_bytes(bytes([255, 127, 14, 255]), "big")] * sc.n_uavs


def test_live_grpc_sink_and_file_together(sim, client_bus, tmp_path):
    port = free_port()
    _, rrd, rec = run_recorded_episode(client_bus, tmp_path, grpc_port=port, n_uavs=2)
    assert rec.grpc_url == f"rerun+http://127.0.0.1:{port}/proxy"
    assert len(column(rrd, "/world/uavs", "tick")) == small_scenario().n_ticks


def test_bad_messages_are_counted_not_fatal(sim, client_bus, sim_bus, tmp_path):
    rec = EpisodeRecorder(client_bus, "ep2", tmp_path / "ep2.rrd").start()
    deadline = time.monotonic() + 10
    while client_bus.stats.snapshot()["rejected"] < 1:
        assert time.monotonic() < deadline, "the invalid WorldState was never rejected"
        sim_bus.publish_raw(keys.world("ep2"), b'{"tick": -1}', schema="WorldState")
        time.sleep(0.1)
    rec.close()
    assert rec.counts["world"] == 0


def test_node_colors():
    c = node_colors([0, -1, None, 8])
    assert c.shape == (4, 3) and tuple(c[1]) == (255, 127, 14) and tuple(c[2]) == (160, 160, 160)
