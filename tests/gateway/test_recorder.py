"""The recorder logs an episode from the bus into an .rrd that we read back with rr.chunk.RrdReader."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from gw_helpers import free_port, small_scenario
from sim_double import SWITCH_TICKS

from skylane.bus import Bus
from skylane.gateway.recorder import EpisodeRecorder, declutter_labels, metric_series, node_colors
from skylane.schemas import EpisodeAck, EpisodeStart, NetworkState, UavKinematics, WorldState, keys

ORANGE = int.from_bytes(bytes([255, 127, 14, 255]), "big")


def entity_batches(path: Path, entity: str):
    reader = rr.chunk.RrdReader(str(path))
    return [c.to_record_batch() for c in reader.stream().filter(content=entity).to_chunks() if c.entity_path == entity]


def column(path: Path, entity: str, name: str) -> list:
    out: list = []
    for rb in entity_batches(path, entity):
        if name in rb.schema.names:
            out.extend(rb.column(name).to_pylist())
    return out


def at_ticks(path: Path, entity: str, name: str) -> list[tuple[int, object]]:
    """(tick, value) of every row of ``entity`` that holds component ``name``."""
    out: list = []
    for rb in entity_batches(path, entity):
        if name in rb.schema.names and "tick" in rb.schema.names:
            out.extend(
                (t, v) for t, v in zip(rb.column("tick").to_pylist(), rb.column(name).to_pylist(), strict=True) if v
            )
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
    assert rec.errors == 0 and rec.optimized, "the closed recording is compacted (rerun rrd optimize)"
    reader = rr.chunk.RrdReader(str(rrd))
    (entry,) = reader.recordings()
    assert (entry.application_id, entry.recording_id) == ("skylane", "ep1")
    schema = str(reader.store().schema())
    for entity in (
        "/world/uavs:Points3D:positions",
        "/world/uavs:Points3D:labels",
        "/world/trajectories/0000:LineStrips3D:strips",
        "/world/associations:LineStrips3D:strips",
        "/world/bs:Cylinders3D:centers",
        "/world/haps:Points3D:positions",
        "/world/no_fly:Cylinders3D:radii",
        "/mbit_s/uav:Scalars:scalars",
        "/db/uav:Scalars:scalars",
        "/mbit_s/haps:Scalars:scalars",
        "/mbit_s/fleet/fleet_mean:Scalars:scalars",
        "/uavs/node:Scalars:scalars",
        "/reward/episode/r_tran:Scalars:scalars",
        "/count/episode/handovers:Scalars:scalars",
        "/deg/attitude:Scalars:scalars",
        "/deg_s/body_rates:Scalars:scalars",
        "/key:TextDocument:text",
        "/events/handover:TextLog:text",
        "/events/haps:TextLog:text",
        "/events/reflection:TextLog:text",
        "/events/llm:TextLog:text",
        "/events/status:TextLog:text",
    ):
        assert entity in schema, f"{entity} missing from the recording"
    assert "/metrics/" not in schema and "ticks:Scalars" not in schema, "the ticks counter is not a metric"
    ticks = column(rrd, "/world/uavs", "tick")
    assert sorted(ticks) == list(range(sc.n_ticks)), "one UAV position frame per tick"
    times = column(rrd, "/world/uavs", "sim_time")
    assert [t.total_seconds() for t in times] == pytest.approx([k * sc.sim.tick_s for k in ticks])
    labels = column(rrd, "/world/uavs", "Points3D:labels")[0]
    assert {lb for lb in labels if lb} <= {f"uav {i}" for i in range(sc.n_uavs)} and labels[0] == "uav 0"
    # Every UAV switches node twice (BS → HAPS → BS): 2·M handover lines.
    handovers = texts(rrd, "/events/handover")
    assert len(handovers) == len(SWITCH_TICKS) * sc.n_uavs
    assert any("BS 0 → HAPS" in t for t in handovers) and any("HAPS → BS 1" in t for t in handovers)
    rates = column(rrd, "/mbit_s/uav", "Scalars:scalars")
    assert len(rates) == sc.n_ticks and np.allclose(rates[0], [5.0, 5.1, 5.2, 5.3])
    # Per-UAV series are coloured by serving node: HAPS orange while the HAPS serves every UAV.
    by_tick = dict(at_ticks(rrd, "/mbit_s/uav", "SeriesLines:colors"))
    assert by_tick[SWITCH_TICKS[0]] == [ORANGE] * sc.n_uavs and len(by_tick) == len(SWITCH_TICKS) + 1
    attitude = column(rrd, "/deg/attitude", "Scalars:scalars")
    assert len(attitude) == sc.n_ticks and len(attitude[0]) == 3 * sc.n_uavs  # roll, pitch, yaw of every UAV
    names = column(rrd, "/deg/attitude", "SeriesLines:names")[0]
    assert names[: sc.n_uavs + 1] == [f"uav {i} roll" for i in range(sc.n_uavs)] + ["uav 0 pitch"]
    # UAVs per serving node: all on the HAPS in the middle phase
    per_node = dict(at_ticks(rrd, "/uavs/node", "Scalars:scalars"))
    assert per_node[SWITCH_TICKS[0] + 1][sc.channel.n_bs :] == [sc.n_uavs, 0]
    llm = texts(rrd, "/events/llm")
    assert "PROMPT:" in llm[0] and '"maneuver": "cruise"' in llm[0]
    # ticks.csv (written by the sim beside the recording) is added as per-tick series when it closes.
    # ticks.csv (written by the sim beside the recording) is added per tick, in its unit, when it closes.
    # (the sim double's live status carries the same metric: its points land in the same series)
    per_tick = at_ticks(rrd, "/mbit_s/fleet/mean_rate_bps", "Scalars:scalars")
    assert set(range(sc.n_ticks)) <= {t for t, _ in per_tick} <= set(range(sc.n_ticks + 1))
    assert sum(v == pytest.approx([5.15]) for _, v in per_tick) >= sc.n_ticks
    times = column(rrd, "/mbit_s/fleet/mean_rate_bps", "sim_time")
    assert len(times) == len(per_tick) and max(times).total_seconds() == pytest.approx(sc.duration_s)
    status = texts(rrd, "/events/status")
    assert any("completed" in s for s in status)
    # Association colours follow the serving node: HAPS orange in the middle phase.
    assoc_colors = column(rrd, "/world/associations", "LineStrips3D:colors")
    assoc_ticks = column(rrd, "/world/associations", "tick")
    mid = assoc_colors[assoc_ticks.index(SWITCH_TICKS[0] + 1)]
    assert mid == [ORANGE] * sc.n_uavs
    # Trails keep the association history: the last trail holds, per UAV, a BS stretch, a HAPS stretch, a BS one.
    strips = column(rrd, "/world/trajectories/0000", "LineStrips3D:strips")[-1]
    trail_colours = column(rrd, "/world/trajectories/0000", "LineStrips3D:colors")[-1]
    assert len(strips) == 3 * sc.n_uavs and trail_colours.count(ORANGE) == sc.n_uavs


def test_long_trails_are_logged_in_blocks(tmp_path):
    """450 ticks: three trail entities, each logged again only while it grows; a block starts where the last
    one ended, and a handover inside a block splits it into one strip per serving node."""
    sc = small_scenario(n_uavs=2, duration_s=450 * 0.05)
    rec = EpisodeRecorder(None, "trail", tmp_path / "t.rrd", scenario=sc)  # type: ignore[arg-type]
    rec._info_tried = True  # no bus: no channel geometry
    rec.start_sinks()
    for k in range(450):
        kin = [UavKinematics(position_m=(float(k), float(m), 100.0), velocity_mps=(1, 0, 0), euler_rad=(0, 0, 0),
                             angular_velocity_radps=(0, 0, 0), rpm=(1, 1, 1, 1)) for m in range(2)]  # fmt: skip
        rec.handle("world", WorldState(episode_id="trail", tick=k, sim_time_s=k * 0.05, uavs=kin,
                                       targets_m=[(0, 0, 0)] * 2, active=[True, True]))  # fmt: skip
        node = -1 if 250 <= k < 300 else 0  # UAV 0 and 1 on the HAPS between ticks 250 and 300
        rec.handle("net", NetworkState(episode_id="trail", tick=k, serving_node=[node, node],
                                       serving_distance_m=[1.0] * 2, sinr_db=[5.0] * 2, rate_bps=[1e6] * 2,
                                       weighted_rate_bps=[1e6] * 2, handover=[False] * 2, handover_count=[0] * 2,
                                       loads=[0] * 5, haps_load_bps=0.0, haps_capacity_bps=1e8))  # fmt: skip
    rec.close()
    assert rec.errors == 0
    blocks = [column(tmp_path / "t.rrd", f"/world/trajectories/{b:04d}", "LineStrips3D:strips") for b in range(3)]
    assert [len(b) for b in blocks] == [10, 10, 3]  # ticks 20..180 every 20, and at 200 where it ends; 420, 440, close
    first, second, third = (b[-1] for b in blocks)
    assert first[0][-1] == second[0][0] and second[-1][-1] == third[-1][0], "blocks join up"
    assert len(second) == 3 * 2, "BS, HAPS, BS stretches for each UAV in block 1"
    haps = [s for s, c in zip(second, column(tmp_path / "t.rrd", "/world/trajectories/0001", "LineStrips3D:colors")[-1],
                              strict=True) if c == ORANGE]  # fmt: skip
    # the world of tick k carries the node of net k−1: the HAPS stretch runs from 251 to 301
    assert [p[0] for p in haps[0]] == [251.0, 260.0, 280.0, 300.0, 301.0]
    assert third[0][-1][0] == 449.0, "the trail reaches the last position"


def test_metric_series_groups_by_unit():
    assert metric_series("ticks") is None and metric_series("sim_time_s") is None
    assert metric_series("handovers") == ("count/episode/handovers", 1.0)
    assert metric_series("avg_data_rate_mbps") == ("mbit_s/fleet/avg_data_rate_mbps", 1.0)
    assert metric_series("mean_rate_bps") == ("mbit_s/fleet/mean_rate_bps", 1e-6)
    assert metric_series("mission_completion") == ("percent/episode/mission_completion", 100.0)
    assert metric_series("haps_capacity_violation_pct") == ("percent/episode/haps_capacity_violation_pct", 1.0)
    assert metric_series("mean_r_tran") == ("reward/episode/mean_r_tran", 1.0)
    assert metric_series("latency_p99_s") is None


def test_declutter_labels():
    pos = np.array([[0, 0, 0], [10, 0, 0], [100, 0, 0], [105, 0, 0], [300, 0, 0]], dtype=float)
    assert declutter_labels(pos, list("abcde"), 50.0) == ["a", "", "c", "", "e"]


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
