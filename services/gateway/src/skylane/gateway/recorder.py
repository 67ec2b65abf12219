"""Record one episode from the bus into a Rerun recording (``.rrd`` file, optionally served live over gRPC).

The recorder subscribes to the episode's keys (``skylane/ep/<episode>/…``: status, world, net and the
haps / reflection / llm events). Time is the sim's clock: every entity is logged on the ``sim_time``
timeline (seconds, the one the viewer shows) and on ``tick``. One colour scheme everywhere: a UAV is
drawn in the colour of the node serving it (BS palette, HAPS orange, outage grey), in the 3D view and in
every per-UAV plot; the ``key`` document spells it out, so no plot carries a legend. Entities (the first
path segment of every plotted entity is its unit, one panel per unit group):

* ``world/uavs``          Points3D, one instance per UAV, coloured by serving node, labels decluttered
                          (a label is left out when an already labelled UAV is closer than
                          :data:`LABEL_SEPARATION` of the airspace's width)
* ``world/trajectories/<block>``  LineStrips3D, the flown path of every UAV, one strip per stretch flown
                          under one serving node, in that node's colour (the association history); one entity
                          per 200 ticks (10 s at 20 Hz)
* ``world/associations``  LineStrips3D UAV → serving BS / HAPS, coloured by node
* ``world/bs``, ``world/haps``, ``world/no_fly``, ``world/airspace``  static geometry
* ``mbit_s/uav``          Scalars, data rate per UAV (series ``uav i``, coloured by serving node)
* ``mbit_s/fleet/*``      fleet mean rate per tick (live); running average, weighted mean (status / ticks.csv)
* ``mbit_s/haps/*``       HAPS load ℓ and C_max
* ``db/uav``              SINR per UAV
* ``uavs/node``           UAVs per serving node (series BS k, HAPS, outage); ``uavs/episode/n_active``
* ``deg/attitude``        roll, pitch and yaw per UAV from the WorldState (series ``uav i roll`` …, yaw
                          hidden by default); ``deg_s/body_rates``  body rates p, q, r per UAV (deg/s)
* ``count/episode/*``     cumulative event counts (collisions, close encounters, handovers, fallbacks, ...)
* ``percent/episode/*``   shares (mission completion, HAPS over capacity)
* ``reward/episode/*``    per-tick reward terms
* ``events/handover``, ``events/haps``, ``events/reflection``, ``events/llm``, ``events/status``  TextLog

The live EpisodeStatus metrics go to their unit group (:func:`metric_series`; the ``ticks`` counter and
other bookkeeping are not plotted); every numeric column of the sim's ticks.csv is added the same way
when the recording is closed. The blueprint follows the latest time, so a finished recording opens at its
last tick; the file is compacted when closed (:func:`optimize_recording`), so it loads fast. Bus callbacks
only enqueue; one worker thread does the logging, so a slow log call never stalls the bus threads and
messages are logged in arrival order.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import queue
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from pydantic import BaseModel

from skylane.bus import Bus, BusError
from skylane.schemas import keys
from skylane.schemas.agent import LlmExchange, Reflection
from skylane.schemas.episode import EpisodeState, EpisodeStatus, TickRequest
from skylane.schemas.haps import HapsDirective
from skylane.schemas.network import ChannelInfo, NetworkState
from skylane.schemas.nodes import HAPS, NO_NODE, to_slots
from skylane.schemas.scenario import ScenarioConfig
from skylane.schemas.world import WorldState

from .rerun_streams import set_sinks

log = logging.getLogger("skylane.gateway.recorder")

APPLICATION_ID = "skylane"
FINAL_STATES = frozenset({EpisodeState.completed, EpisodeState.failed, EpisodeState.stopped})
#: The viewer's time axis: the sim's clock in seconds.
TIMELINE = "sim_time"

_BS_COLORS = np.array(
    [[31, 119, 180], [44, 160, 44], [148, 103, 189], [23, 190, 207], [140, 86, 75], [227, 119, 194], [188, 189, 34]],
    dtype=np.uint8,
)
_BS_COLOR_NAMES = ("blue", "green", "purple", "cyan", "brown", "pink", "olive")
_HAPS_COLOR = np.array([255, 127, 14], dtype=np.uint8)
_OUTAGE_COLOR = np.array([160, 160, 160], dtype=np.uint8)
_TRAJECTORY_EVERY_TICKS = 20
_TRAIL_BLOCK_TICKS = 200
#: Seconds of logging per chunk (the SDK's batcher); the file is compacted when the recording closes.
LIVE_FLUSH_S = 0.5
#: A UAV's label is left out when a UAV labelled before it is closer than this share of the airspace's width.
LABEL_SEPARATION = 0.12
_STOP = object()
_UNKNOWN = -99  # a trail sample taken before the first network state named the serving node

#: Fixed colour of each plotted episode series (the key names them); others get the viewer's default.
SERIES_COLORS: dict[str, tuple[int, int, int]] = {
    "collision_events": (214, 39, 40),
    "close_encounters": (255, 127, 14),
    "handovers": (31, 119, 180),
    "all_handovers": (23, 190, 207),
    "vertical_handovers": (148, 103, 189),
    "fallback_actions": (160, 160, 160),
    "deadline_misses": (140, 86, 75),
    "separation_violations": (227, 119, 194),
    "mission_completion": (44, 160, 44),
    "haps_capacity_violation_pct": (214, 39, 40),
    "mean_r_tran": (31, 119, 180),
    "mean_r_tele": (44, 160, 44),
    "r_tran": (31, 119, 180),
    "r_tele": (44, 160, 44),
    "fleet_mean": (240, 240, 240),
    "avg_data_rate_mbps": (188, 189, 34),
    "mean_wr_mbps": (23, 190, 207),
    "n_active": (240, 240, 240),
}

#: Per-UAV entities and their blocks of M series each (``uav i`` + suffix), all coloured by serving node.
PER_UAV_SERIES: dict[str, tuple[str, ...]] = {
    "mbit_s/uav": ("",),
    "db/uav": ("",),
    "deg/attitude": (" roll", " pitch", " yaw"),
    "deg_s/body_rates": (" p", " q", " r"),
}

#: Not plotted: the time axis itself, bookkeeping, and what another panel already shows.
_NOT_PLOTTED = frozenset(
    {"tick", "ticks", "sim_time_s", "n_uavs", "wall_time_s", "real_time_factor", "haps_users", "outage",
     "haps_load_mbps", "mean_rate_mbps", "haps_violation", "aggregate_rate_mbps"}
)  # fmt: skip
_REWARDS = frozenset({"r_tran", "r_tele", "mean_r_tran", "mean_r_tele", "transport_reward", "telecom_reward"})
_FRACTIONS = frozenset({"mission_completion", "collision_rate", "close_encounter_rate"})


def metric_series(name: str) -> tuple[str, float] | None:
    """Where an episode metric (a live EpisodeStatus metric or a ticks.csv column) is plotted: (entity path
    whose first segment is the unit, scale factor to that unit), or None when it is not plotted."""
    ent = _entity(name)
    if name in _NOT_PLOTTED:
        return None
    if name in _REWARDS:
        return f"reward/episode/{ent}", 1.0
    if name.endswith("_pct"):
        return f"percent/episode/{ent}", 1.0
    if name in _FRACTIONS or name.endswith("_probability"):
        return f"percent/episode/{ent}", 100.0
    for suffix, scale in (("_gbps", 1e3), ("_mbps", 1.0), ("_bps", 1e-6)):
        if name.endswith(suffix):
            return f"mbit_s/fleet/{ent}", scale
    if name == "n_active":
        return "uavs/episode/n_active", 1.0
    if name.endswith("_s") or name.endswith("_ms"):
        return None  # latencies and durations: the sim's own report, not an at-a-glance series
    return f"count/episode/{ent}", 1.0


def node_colors(serving: list[int | None]) -> np.ndarray:
    """(n_uav, 3) uint8 colour per serving node: BS palette by index, HAPS orange, outage grey."""
    out = np.tile(_OUTAGE_COLOR, (len(serving), 1))
    idx = np.array([NO_NODE if s is None else s for s in serving], dtype=np.int64)
    bs = idx >= 0
    out[bs] = _BS_COLORS[idx[bs] % len(_BS_COLORS)]
    out[idx == HAPS] = _HAPS_COLOR
    return out


def declutter_labels(pos: np.ndarray, labels: list[str], min_separation_m: float) -> list[str]:
    """``labels`` with the label of every point closer than ``min_separation_m`` to a point labelled before it
    blanked (greedy in index order), so labels drawn at those points do not overlap."""
    kept: list[int] = []
    out = list(labels)
    for i in range(len(pos)):
        if kept and np.min(np.linalg.norm(pos[kept] - pos[i], axis=1)) < min_separation_m:
            out[i] = ""
        else:
            kept.append(i)
    return out


def colour_key(n_bs: int | None = None) -> str:
    """The ``key`` document: what every colour means (the recording's one legend)."""
    bs = (
        ", ".join(f"BS {b} {_BS_COLOR_NAMES[b % len(_BS_COLOR_NAMES)]}" for b in range(n_bs))
        if n_bs
        else "BS k blue, green, purple, cyan, …"
    )
    return (
        f"**Colour = serving node** (UAVs, trails, associations, every per-UAV plot): {bs}, HAPS orange, "
        "outage grey. Hover a line for its UAV.\n\n"
        "HAPS: load ℓ orange, C_max red · UAVs per node: node colours, active white · Fleet rate: mean white, "
        "running average olive, weighted cyan · Events: collisions red, close encounters orange, handovers blue, "
        "fallbacks grey, deadline misses brown · Shares: mission completion green, HAPS over capacity red · "
        "Rewards per tick (from ticks.csv, at the end): R_tran blue, R_tele green · Attitude: yaw is logged "
        "but hidden (select deg/attitude to show it)."
    )


def optimize_recording(path: Path, timeout_s: float = 120.0) -> bool:
    """Compact a finished recording's chunks in place (``rerun rrd optimize``, the CLI in the rerun-sdk wheel):
    a viewer loads a few large chunks many times faster than the thousands of small ones a live episode writes
    (a 60 s, 10-UAV episode: 327 → 35 chunks). The original stays when that fails (logged); True when done."""
    tmp = path.with_name(path.name + ".optimized")
    cmd = [sys.executable, "-m", "rerun_cli", "rrd", "optimize", str(path), "-o", str(tmp)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
        if proc.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [""]
            log.warning("recording not optimized", extra={"path": str(path), "rc": proc.returncode, "error": tail[0]})
            return False
        os.replace(tmp, path)
        return True
    except (OSError, subprocess.TimeoutExpired) as exc:
        log.warning("recording not optimized", extra={"path": str(path), "error": str(exc)})
        return False
    finally:
        tmp.unlink(missing_ok=True)


def _series_view(origin: str, name: str, contents: str = "$origin/**") -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(origin=origin, contents=contents, name=name, plot_legend=rrb.PlotLegend(visible=False))


def blueprint() -> rrb.Blueprint:
    """3D scene with the colour key and the text log, beside time-series panels of one unit group each (no
    legends: the key explains the colours; the episode's counts, shares, rewards and fleet rates share one
    row as tabs, so only one of them is drawn at a time); the time panel on sim time, following the latest
    data."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="/world", name="Airspace"),
                rrb.Horizontal(
                    rrb.TextDocumentView(origin="/key", name="Colour key"),
                    rrb.TextLogView(origin="/events", name="Events, LLM and reflections"),
                    column_shares=[1, 1],
                ),
                row_shares=[2, 1],
            ),
            rrb.Vertical(
                rrb.Horizontal(
                    _series_view("/mbit_s/uav", "Data rate per UAV (Mbit/s)"),
                    _series_view("/db/uav", "SINR per UAV (dB)"),
                ),
                rrb.Horizontal(
                    _series_view("/mbit_s/haps", "HAPS load and C_max (Mbit/s)"),
                    _series_view("/uavs", "UAVs per serving node (UAVs)"),
                ),
                rrb.Horizontal(
                    _series_view("/deg/attitude", "Roll, pitch per UAV (deg)"),
                    _series_view("/deg_s/body_rates", "Body rates p, q, r per UAV (deg/s)"),
                ),
                rrb.Tabs(
                    _series_view("/count/episode", "Events so far (count)"),
                    _series_view("/mbit_s/fleet", "Fleet data rate (Mbit/s)"),
                    _series_view("/percent/episode", "Shares (%)"),
                    _series_view("/reward/episode", "Rewards per tick (dimensionless)"),
                ),
            ),
            column_shares=[5, 4],
        ),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="following"),
        collapse_panels=True,
    )


class EpisodeRecorder:
    """Log every message of episode ``episode_id`` into ``rrd_path``; serve it live on ``grpc_port`` if given.

    ``scenario`` (optional) adds the no-fly zones and the airspace box. Call :meth:`start`, then
    :meth:`close` (idempotent) to flush and write the file footer; :attr:`finished` is set when the
    sim's final EpisodeStatus has been logged.
    """

    def __init__(
        self,
        bus: Bus,
        episode_id: str,
        rrd_path: str | Path,
        grpc_port: int | None = None,
        *,
        scenario: ScenarioConfig | None = None,
        grpc_bind_ip: str = "127.0.0.1",
        info_timeout_s: float = 2.0,
    ) -> None:
        self.bus, self.episode_id, self.rrd_path = bus, episode_id, Path(rrd_path)
        self.grpc_port, self.grpc_bind_ip, self.scenario = grpc_port, grpc_bind_ip, scenario
        self.info_timeout_s = info_timeout_s
        self.finished = threading.Event()
        self.counts: dict[str, int] = {"world": 0, "net": 0, "status": 0, "haps": 0, "reflection": 0, "llm": 0}
        self.errors = 0
        self.optimized = False
        self._q: queue.Queue = queue.Queue()
        self._subs: list = []
        self._worker: threading.Thread | None = None
        self._closed = False
        self._lock = threading.Lock()
        self._info: ChannelInfo | None = None
        self._haps_display: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._info_tried = False
        self._trail: list[list[tuple[np.ndarray, int | None]]] = []  # per UAV: (position, serving node) samples
        self._trail_node: list[int | None] = []  # per UAV: the node of its last trail sample
        self._positions: np.ndarray | None = None  # (n_uav, 3) latest
        self._serving: list[int | None] | None = None
        self._series_colours: tuple | None = None  # serving nodes the per-UAV series colours were logged for
        self._node_series: int | None = None  # number of BSs the UAVs-per-node series were named for
        self._trail_block = 0
        self._tick_s: float | None = scenario.sim.tick_s if scenario is not None else None
        self._plotted: set[str] = set()  # live metrics logged so far (a final summary adds no new series)
        self._last_state: EpisodeState | None = None
        self._seen_events: set[str] = set()
        # Chunks of half a second: a live viewer ingests a few large chunks per second, not one per entity per tick.
        self.rec = rr.RecordingStream(
            APPLICATION_ID, recording_id=episode_id, batcher_config=rr.ChunkBatcherConfig(flush_tick=LIVE_FLUSH_S)
        )

    # --- lifecycle ------------------------------------------------------------------------------
    @property
    def grpc_url(self) -> str | None:
        return None if self.grpc_port is None else f"rerun+http://{self.grpc_bind_ip}:{self.grpc_port}/proxy"

    def start(self) -> EpisodeRecorder:
        """Open the sinks, start the worker, subscribe to the episode's keys."""
        self.start_sinks()
        self._worker = threading.Thread(target=self._run, name=f"recorder-{self.episode_id}", daemon=True)
        self._worker.start()
        ep = self.episode_id
        for key, model, kind in (
            (keys.status(ep), EpisodeStatus, "status"),
            (keys.world(ep), WorldState, "world"),
            (keys.net(ep), NetworkState, "net"),
            (keys.events(ep, "haps"), HapsDirective, "haps"),
            (keys.events(ep, "reflection"), Reflection, "reflection"),
            (keys.events(ep, "llm"), LlmExchange, "llm"),
        ):
            self._subs.append(self.bus.subscribe(key, model, self._enqueue(kind)))
        return self

    def start_sinks(self) -> None:
        """Open the file (and live gRPC) sinks with the blueprint and log the static scene."""
        self.rrd_path.parent.mkdir(parents=True, exist_ok=True)
        sinks: list = [rr.FileSink(str(self.rrd_path))]
        if self.grpc_port is not None:
            sinks.append(rr.GrpcServerSink(self.grpc_bind_ip, self.grpc_port, server_memory_limit="256MiB"))
        set_sinks(self.rec, sinks, blueprint())  # not rec.set_sinks: its blueprint stream would stay (rerun_streams)
        self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        n_bs = self.scenario.channel.n_bs if self.scenario is not None else None
        self.rec.log("key", rr.TextDocument(colour_key(n_bs), media_type=rr.MediaType.MARKDOWN), static=True)
        self._log_static_series_styles()
        self._log_scenario_geometry()

    def _enqueue(self, kind: str):
        def cb(msg: BaseModel, _key: str) -> None:
            self._q.put((kind, msg))

        return cb

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop listening, log what is queued, flush and finalize the file."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # the bus may already be closed
                pass
        self._q.put(_STOP)
        if self._worker is not None:
            self._worker.join(timeout_s)
        if self._positions is not None and len(self._trail) == len(self._positions):
            # the trails up to the last position (the last periodic point may be up to a second old)
            n = len(self._positions)
            known = bool(self._serving) and len(self._serving) == n
            self._add_trail_points(self._positions, list(self._serving) if known else [_UNKNOWN] * n, force=True)
            self._log_trail_block()
        try:
            self.log_tick_table(self.rrd_path.parent / "ticks.csv")
        except Exception:  # a malformed table must not lose the recording
            self.errors += 1
            log.exception("could not add ticks.csv to the recording", extra={"episode": self.episode_id})
        self.rec.flush()
        self.rec.disconnect()
        self.optimized = optimize_recording(self.rrd_path)

    def log_tick_table(self, path: Path) -> int:
        """Add every plotted numeric column of the sim's per-tick table (:func:`metric_series`) on the sim-time
        and tick timelines. Returns the number of columns logged (0 when the file does not exist, e.g. a
        stopped sim)."""
        if not path.is_file():
            return 0
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        if not rows or "tick" not in rows[0]:
            return 0
        ticks = np.array([int(float(r["tick"])) for r in rows], dtype=np.int64)
        if "sim_time_s" in rows[0]:
            times = np.array([_float(r["sim_time_s"]) for r in rows], dtype=np.float64)
        else:
            times = ticks * self._tick_s if self._tick_s is not None else None
        indexes = [rr.TimeColumn("tick", sequence=ticks)]
        if times is not None and np.isfinite(times).all():
            indexes.append(rr.TimeColumn(TIMELINE, duration=times))
        n = 0
        for col in rows[0]:
            target = metric_series(col)
            if target is None:
                continue
            values = np.array([_float(r[col]) for r in rows], dtype=np.float64)
            if np.isnan(values).all():
                continue  # a text column (e.g. the HAPS action)
            entity, scale = target
            self._style_series(entity, col)
            self.rec.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=values * scale))
            n += 1
        return n

    def wait_finished(self, timeout_s: float) -> bool:
        return self.finished.wait(timeout_s)

    # --- worker ---------------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is _STOP:
                return
            self.handle(*item)

    def handle(self, kind: str, msg: BaseModel) -> None:
        """Log one message (``kind``: status / world / net / haps / reflection / llm) on the calling thread."""
        handler = {
            "status": self._on_status,
            "world": self._on_world,
            "net": self._on_net,
            "haps": self._on_haps,
            "reflection": self._on_reflection,
            "llm": self._on_llm,
        }[kind]
        try:
            handler(msg)
            self.counts[kind] += 1
        except Exception:  # a bad message must not end the recording
            self.errors += 1
            log.exception("recorder failed to log a message", extra={"episode": self.episode_id, "kind": kind})

    def _at(self, tick: int, sim_time_s: float | None = None) -> None:
        self.rec.set_time("tick", sequence=tick)
        if sim_time_s is None and self._tick_s is not None:
            sim_time_s = tick * self._tick_s
        if sim_time_s is not None:
            self.rec.set_time(TIMELINE, duration=sim_time_s)

    def _style_series(self, entity: str, name: str) -> None:
        colour = SERIES_COLORS.get(name)
        self.rec.log(entity, rr.SeriesLines(names=[name], colors=None if colour is None else [colour]), static=True)

    def _log_static_series_styles(self) -> None:
        self._style_series("mbit_s/fleet/fleet_mean", "fleet_mean")
        self.rec.log(
            "mbit_s/haps", rr.SeriesLines(names=["load ℓ", "C_max"], colors=[_HAPS_COLOR, (214, 39, 40)]), static=True
        )

    def _log_node_series_styles(self, n_bs: int) -> None:
        """Names and node colours of the UAVs-per-node series (BS 0..B−1, HAPS, outage), once B is known."""
        if self._node_series is not None:
            return
        self._node_series = n_bs
        colours = np.vstack([_BS_COLORS[np.arange(n_bs) % len(_BS_COLORS)], _HAPS_COLOR, _OUTAGE_COLOR])
        names = [f"BS {b}" for b in range(n_bs)] + ["HAPS", "outage"]
        self.rec.log("uavs/node", rr.SeriesLines(names=names, colors=colours), static=True)

    def _log_per_uav_series_styles(self, n: int) -> None:
        """Series names of the per-UAV entities (one block of M series per quantity); yaw hidden by default."""
        for entity, blocks in PER_UAV_SERIES.items():
            names = [f"uav {i}{suffix}" for suffix in blocks for i in range(n)]
            visible = [suffix != " yaw" for suffix in blocks for _ in range(n)]
            self.rec.log(entity, rr.SeriesLines(names=names, visible_series=visible), static=True)

    def _colour_series_by_node(self, n: int) -> None:
        """Per-UAV series in the colour of each UAV's serving node, logged again whenever a node changes."""
        serving = tuple(self._serving) if self._serving and len(self._serving) == n else None
        if serving is None or serving == self._series_colours:
            return
        self._series_colours = serving
        colours = node_colors(list(serving))
        for entity, blocks in PER_UAV_SERIES.items():
            self.rec.log(entity, rr.SeriesLines.from_fields(colors=np.tile(colours, (len(blocks), 1))))

    def _log_scenario_geometry(self) -> None:
        if self.scenario is None:
            return
        sim = self.scenario.sim
        if sim.no_fly_zones:
            self.rec.log(
                "world/no_fly",
                rr.Cylinders3D(
                    lengths=[z.height_m for z in sim.no_fly_zones],
                    radii=[z.radius_m for z in sim.no_fly_zones],
                    centers=[(*z.center_xy_m, z.height_m / 2) for z in sim.no_fly_zones],
                    colors=[[220, 40, 40, 70]] * len(sim.no_fly_zones),
                    fill_mode=rr.components.FillMode.TransparentFillMajorWireframe,
                ),
                static=True,
            )
        x, y, z = sim.airspace_m
        self.rec.log(
            "world/airspace",
            rr.Boxes3D(centers=[[x / 2, y / 2, z / 2]], half_sizes=[[x / 2, y / 2, z / 2]], colors=[[120, 120, 120]]),
            static=True,
        )

    def _ensure_info(self) -> None:
        """Static BS/HAPS geometry, asked of the channel once the episode is under way."""
        if self._info_tried:
            return
        self._info_tried = True
        try:
            info = self.bus.request(
                keys.channel(self.episode_id, "info"),
                TickRequest(episode_id=self.episode_id, tick=0),
                ChannelInfo,
                self.info_timeout_s,
            )
        except BusError as exc:
            log.warning("no channel info; BS/HAPS geometry not recorded", extra={"error": str(exc)})
            return
        self._info = info
        bs = np.asarray(info.bs_positions_m, dtype=np.float64).reshape(-1, 3)
        if len(bs):
            self.rec.log(
                "world/bs",
                rr.Cylinders3D(
                    lengths=np.maximum(bs[:, 2], 1.0),
                    radii=np.full(len(bs), 8.0),
                    centers=np.column_stack([bs[:, :2], bs[:, 2] / 2]),
                    colors=_BS_COLORS[np.arange(len(bs)) % len(_BS_COLORS)],
                    labels=[f"BS {b}" for b in range(len(bs))],
                ),
                static=True,
            )
        self.rec.log("key", rr.TextDocument(colour_key(len(bs)), media_type=rr.MediaType.MARKDOWN), static=True)
        # The HAPS flies at ~20 km over a ~300 m corridor: drawn to scale it would shrink the scene to a dot,
        # so it is drawn just above the airspace, with its true altitude in the label.
        hx, hy, hz = info.haps_position_m
        top = self.scenario.sim.airspace_m[2] if self.scenario is not None else 300.0
        self._haps_display = (hx, hy, min(hz, 1.6 * top))
        self.rec.log(
            "world/haps",
            rr.Points3D(
                [self._haps_display], radii=[12.0], colors=[_HAPS_COLOR], labels=[f"HAPS ({hz / 1000:.0f} km)"]
            ),
            static=True,
        )
        self.rec.log(
            "world/haps_capacity_mbps",
            rr.TextDocument(f"C_max = {info.haps_capacity_bps / 1e6:.1f} Mbit/s"),
            static=True,
        )

    def _on_world(self, w: WorldState) -> None:
        self._ensure_info()
        pos = np.asarray([u.position_m for u in w.uavs], dtype=np.float64).reshape(-1, 3)
        self._positions = pos
        if w.tick > 0 and self._tick_s is None:
            self._tick_s = w.sim_time_s / w.tick
        self._at(w.tick, w.sim_time_s)
        n = len(pos)
        if self.counts["world"] == 0:
            self._log_per_uav_series_styles(n)
        known = bool(self._serving) and len(self._serving) == n
        colors = node_colors(self._serving) if known else None
        labels = [f"uav {i}" if w.active[i] else f"uav {i} (done)" for i in range(n)]
        width = max(self.scenario.sim.airspace_m[:2]) if self.scenario is not None else float(np.ptp(pos[:, :2]) or 1.0)
        labels = declutter_labels(pos, labels, LABEL_SEPARATION * width)
        self.rec.log("world/uavs", rr.Points3D(pos, labels=labels, colors=colors, radii=np.full(n, 6.0)))
        self._log_flight(w)
        self._colour_series_by_node(n)
        serving = list(self._serving) if known else [_UNKNOWN] * n
        self._extend_trails(w.tick, pos, serving, final=bool(w.completed) or not any(w.active))
        for kind, ids in (
            ("collision", [f"{a}-{b}" for a, b in w.collisions]),
            ("no-fly entry", w.no_fly_entries),
            ("out of airspace", w.out_of_airspace),
            ("mission completed", w.completed),
        ):
            if ids:
                self.rec.log("events/world", rr.TextLog(f"tick {w.tick}: {kind}: {ids}", level="WARN"))

    def _log_flight(self, w: WorldState) -> None:
        """Attitude (roll, pitch, yaw) and body rates (p, q, r) of every UAV, in degrees and degrees per second."""
        euler = np.degrees(np.asarray([u.euler_rad for u in w.uavs], dtype=np.float64).reshape(-1, 3))
        rates = np.degrees(np.asarray([u.angular_velocity_radps for u in w.uavs], dtype=np.float64).reshape(-1, 3))
        self.rec.log("deg/attitude", rr.Scalars(euler.T.reshape(-1)))  # roll of every UAV, then pitch, then yaw
        self.rec.log("deg_s/body_rates", rr.Scalars(rates.T.reshape(-1)))

    def _extend_trails(self, tick: int, pos: np.ndarray, serving: list[int | None], final: bool) -> None:
        """Add a trail point per UAV every :data:`_TRAJECTORY_EVERY_TICKS` ticks and wherever its serving node
        changed; every :data:`_TRAJECTORY_EVERY_TICKS` ticks, log the trails as one strip per stretch flown
        under one node, in that node's colour. The trails are cut into blocks of :data:`_TRAIL_BLOCK_TICKS`
        ticks, one entity each (``world/trajectories/<block>``): a block is logged again only while it grows,
        so what a tick logs stays bounded however long the episode."""
        n = len(pos)
        if len(self._trail) != n:
            self._trail = [[] for _ in range(n)]
            self._trail_node = [None] * n
        periodic = tick % _TRAJECTORY_EVERY_TICKS == 0 or final
        block = tick // _TRAIL_BLOCK_TICKS
        if block != self._trail_block:
            # close the old block here; the new one starts at this point, under the node serving here
            self._add_trail_points(pos, serving, force=True)
            self._log_trail_block()
            self._trail = [samples[-1:] for samples in self._trail]
            self._trail_block = block
        else:
            self._add_trail_points(pos, serving, force=periodic)
        if periodic:
            self._log_trail_block()

    def _add_trail_points(self, pos: np.ndarray, serving: list[int | None], force: bool) -> None:
        for m in range(len(pos)):
            node = serving[m]
            if self._trail[m] and self._trail_node[m] is _UNKNOWN and node is not _UNKNOWN:
                # the first world states come before the first network state: their stretch is the first node's
                self._trail[m] = [(p, node) for p, _ in self._trail[m]]
                self._trail_node[m] = node
            if force or not self._trail[m] or node != self._trail_node[m]:
                self._trail[m].append((pos[m].copy(), node))
                self._trail_node[m] = node

    def _log_trail_block(self) -> None:
        strips: list[np.ndarray] = []
        nodes: list[int | None] = []
        for samples in self._trail:
            if not samples:
                continue
            run = [samples[0][0]]
            for (p, node), (_, prev_node) in zip(samples[1:], samples[:-1], strict=True):
                run.append(p)  # the stretch up to this point was flown under the previous node
                if node != prev_node:
                    strips.append(np.asarray(run))
                    nodes.append(prev_node)
                    run = [p]
            if len(run) > 1:
                strips.append(np.asarray(run))
                nodes.append(samples[-1][1])
        if strips:
            self.rec.log(
                f"world/trajectories/{self._trail_block:04d}",
                rr.LineStrips3D(strips, colors=node_colors(nodes), radii=0.8),
            )

    def _on_net(self, n: NetworkState) -> None:
        self._ensure_info()
        self._at(n.tick)
        prev = self._serving
        self._serving = np.asarray(n.serving_node).tolist()
        rates = np.asarray(n.rate_bps, dtype=np.float64) / 1e6
        sinr = np.asarray(n.sinr_db, dtype=np.float64)  # NaN: no serving link
        self.rec.log("mbit_s/uav", rr.Scalars(rates))
        self.rec.log("db/uav", rr.Scalars(sinr))
        self._colour_series_by_node(len(rates))
        if len(rates):
            self.rec.log("mbit_s/fleet/fleet_mean", rr.Scalars([float(rates.mean())]))
        self.rec.log("mbit_s/haps", rr.Scalars([n.haps_load_bps / 1e6, n.haps_capacity_bps / 1e6]))
        idx = np.asarray(n.serving_node, dtype=np.int64)  # node codes
        if self._info is not None:
            n_bs = len(self._info.bs_positions_m)
        elif self.scenario is not None:
            n_bs = self.scenario.channel.n_bs
        else:
            n_bs = int(max(idx.max(initial=-1) + 1, 0))
        self._log_node_series_styles(n_bs)
        slots = to_slots(idx, n_bs)  # BSs, then the HAPS at B; outage counted at B + 1
        counts = np.bincount(np.where(slots == NO_NODE, n_bs + 1, slots), minlength=n_bs + 2)
        self.rec.log("uavs/node", rr.Scalars(counts[: n_bs + 2].astype(np.float64)))
        changed = [
            (m, None if prev is None or m >= len(prev) else prev[m], node)
            for m, node in enumerate(self._serving)
            if (prev is not None and (m >= len(prev) or prev[m] != node)) or (m < len(n.handover) and n.handover[m])
        ]
        for m, old, new in changed:
            self.rec.log("events/handover", rr.TextLog(f"tick {n.tick}: uav {m}: {_node(old)} → {_node(new)}"))
        pos = self._positions
        if pos is not None and len(pos) == len(n.serving_node) and self._info is not None:
            # Node table in the loads layout: BSs 0..B-1 then the HAPS at row B.
            table = np.vstack([np.asarray(self._info.bs_positions_m, dtype=np.float64).reshape(-1, 3),
                               np.asarray(self._haps_display, dtype=np.float64)])  # fmt: skip
            slot = to_slots(idx, len(table) - 1)
            ok = (slot >= 0) & (slot < len(table))
            ends = table[slot[ok]]  # (n_served, 3)
            strips = np.stack([pos[ok], ends], axis=1)  # (n_served, 2, 3)
            self.rec.log(
                "world/associations",
                rr.LineStrips3D(strips, colors=node_colors(self._serving)[ok], radii=0.4),
            )

    def _on_status(self, s: EpisodeStatus) -> None:
        self._at(s.tick)
        final = s.state in FINAL_STATES
        for name, value in s.metrics.items():
            if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
                continue
            target = metric_series(name)
            if target is None or (final and name not in self._plotted):
                continue  # a final summary's extra keys would be single points at the last tick
            entity, scale = target
            if name not in self._plotted:
                self._plotted.add(name)
                self._style_series(entity, name)
            self.rec.log(entity, rr.Scalars([float(value) * scale]))
        if s.state is not self._last_state or final:
            level = "ERROR" if s.state is EpisodeState.failed else "INFO"
            text = f"tick {s.tick}/{s.total_ticks}: episode {s.state.value}" + (f" ({s.reason})" if s.reason else "")
            self.rec.log("events/status", rr.TextLog(text, level=level))
            self._last_state = s.state
        for ev in s.events:  # the sim repeats its recent events in every status: log each once
            if ev not in self._seen_events:
                self._seen_events.add(ev)
                self.rec.log("events/status", rr.TextLog(ev, level="WARN"))
        if final:
            self.finished.set()

    def _on_haps(self, d: HapsDirective) -> None:
        self._at(d.tick)
        ids = f" {d.uav_ids}" if d.uav_ids else ""
        self.rec.log(
            "events/haps", rr.TextLog(f"tick {d.tick}: HAPS {d.action.value}{ids} [{d.source}] {d.rationale}".strip())
        )

    def _on_reflection(self, r: Reflection) -> None:
        self._at(r.tick)
        self.rec.log(
            "events/reflection",
            rr.TextLog(f"tick {r.tick}: {r.tier} {r.agent_id} (w·R = {r.scalar_reward:.3f}): {r.note}", level="WARN"),
        )

    def _on_llm(self, x: LlmExchange) -> None:
        self._at(x.tick)
        self.rec.log(
            "events/llm",
            rr.TextLog(
                f"tick {x.tick}: {x.tier} {x.agent_id} via {x.backend}/{x.model} ({x.outcome}, {x.latency_s:.2f} s)\n"
                f"PROMPT:\n{x.prompt}\nANSWER:\n{x.answer}"
            ),
        )


def _float(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else float("nan")
    except ValueError:
        return float("nan")


def _node(node: int | None) -> str:
    return "outage" if node is None or node == NO_NODE else ("HAPS" if node == HAPS else f"BS {node}")


def _entity(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name) or "_"
