"""Record one episode from the bus into a Rerun recording (``.rrd`` file, optionally served live over gRPC).

The recorder subscribes to the episode's keys (``skylane/ep/<episode>/…``: status, world, net and the
haps / reflection / llm events) and logs:

* ``world/uavs``          Points3D, one instance per UAV, labelled, coloured by serving node
* ``world/trajectories``  LineStrips3D, the flown path of every UAV (re-logged once per simulated second)
* ``world/associations``  LineStrips3D UAV → serving BS / HAPS, coloured by node
* ``world/bs``, ``world/haps``, ``world/no_fly``, ``world/airspace``  static geometry
* ``metrics/rate_mbps``, ``metrics/sinr_db``  Scalars, one series per UAV
* ``metrics/haps_load_mbps``  Scalars [ℓ, C_max];  ``metrics/handovers``  cumulative count
* ``metrics/episode/<name>``  every numeric live metric of the sim's EpisodeStatus (reward terms, ...)
* ``metrics/ticks/<column>``  every numeric column of the sim's ticks.csv (per-tick reward terms
  ``mean_r_tran`` / ``mean_r_tele``, violations, ...), added from the file when the recording is closed
* ``events/handover``, ``events/haps``, ``events/reflection``, ``events/llm``, ``events/status``  TextLog

Bus callbacks only enqueue; one worker thread does the logging, so a slow log call never stalls the
bus threads and messages are logged in arrival order.
"""

from __future__ import annotations

import csv
import logging
import queue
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
from skylane.schemas.scenario import ScenarioConfig
from skylane.schemas.world import WorldState

log = logging.getLogger("skylane.gateway.recorder")

APPLICATION_ID = "skylane"
FINAL_STATES = frozenset({EpisodeState.completed, EpisodeState.failed, EpisodeState.stopped})

_BS_COLORS = np.array(
    [[31, 119, 180], [44, 160, 44], [148, 103, 189], [23, 190, 207], [140, 86, 75], [227, 119, 194], [188, 189, 34]],
    dtype=np.uint8,
)
_HAPS_COLOR = np.array([255, 127, 14], dtype=np.uint8)
_OUTAGE_COLOR = np.array([160, 160, 160], dtype=np.uint8)
_TRAJECTORY_EVERY_TICKS = 20
_STOP = object()


def node_colors(serving: list[int | None]) -> np.ndarray:
    """(n_uav, 3) uint8 colour per serving node: BS palette by index, HAPS orange, outage grey."""
    out = np.tile(_OUTAGE_COLOR, (len(serving), 1))
    idx = np.array([-2 if s is None else s for s in serving], dtype=np.int64)
    bs = idx >= 0
    out[bs] = _BS_COLORS[idx[bs] % len(_BS_COLORS)]
    out[idx == -1] = _HAPS_COLOR
    return out


def blueprint() -> rrb.Blueprint:
    """3D scene beside time series (rates, SINR, HAPS load, episode metrics) and the text log."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="Airspace"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/metrics/rate_mbps", name="Data rate (Mbit/s)"),
                rrb.TimeSeriesView(origin="/metrics/sinr_db", name="SINR (dB)"),
                rrb.TimeSeriesView(origin="/metrics/haps_load_mbps", name="HAPS load vs C_max (Mbit/s)"),
                rrb.TimeSeriesView(origin="/metrics/episode", name="Episode metrics (live)"),
                rrb.TimeSeriesView(origin="/metrics/ticks", name="Per-tick rewards and metrics (ticks.csv)"),
                rrb.TextLogView(origin="/events", name="Events, LLM and reflections"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed"),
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
        self._q: queue.Queue = queue.Queue()
        self._subs: list = []
        self._worker: threading.Thread | None = None
        self._closed = False
        self._lock = threading.Lock()
        self._info: ChannelInfo | None = None
        self._haps_display: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._info_tried = False
        self._trail: list[np.ndarray] = []  # (n_uav, 3) per recorded tick
        self._positions: np.ndarray | None = None  # (n_uav, 3) latest
        self._serving: list[int | None] | None = None
        self._handovers = 0
        self._last_state: EpisodeState | None = None
        self._seen_events: set[str] = set()
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=episode_id)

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
        self.rec.set_sinks(*sinks, default_blueprint=blueprint())
        self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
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
        try:
            self.log_tick_table(self.rrd_path.parent / "ticks.csv")
        except Exception:  # a malformed table must not lose the recording
            self.errors += 1
            log.exception("could not add ticks.csv to the recording", extra={"episode": self.episode_id})
        self.rec.flush()
        self.rec.disconnect()

    def log_tick_table(self, path: Path) -> int:
        """Add every numeric column of the sim's per-tick table as a series on the tick timeline.

        Returns the number of columns logged (0 when the file does not exist, e.g. a stopped sim).
        """
        if not path.is_file():
            return 0
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        if not rows or "tick" not in rows[0]:
            return 0
        ticks = np.array([int(float(r["tick"])) for r in rows], dtype=np.int64)
        n = 0
        for col in rows[0]:
            if col == "tick":
                continue
            values = np.array([_float(r[col]) for r in rows], dtype=np.float64)
            if np.isnan(values).all():
                continue  # a text column (e.g. the HAPS action)
            self.rec.send_columns(
                f"metrics/ticks/{_entity(col)}",
                indexes=[rr.TimeColumn("tick", sequence=ticks)],
                columns=rr.Scalars.columns(scalars=values),
            )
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
        if sim_time_s is None and self.scenario is not None:
            sim_time_s = tick * self.scenario.sim.tick_s
        if sim_time_s is not None:
            self.rec.set_time("sim_time", duration=sim_time_s)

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
        self._at(w.tick, w.sim_time_s)
        n = len(pos)
        if self.counts["world"] == 0:
            self.rec.log("metrics/rate_mbps", rr.SeriesLines(names=[f"uav {i}" for i in range(n)]), static=True)
            self.rec.log("metrics/sinr_db", rr.SeriesLines(names=[f"uav {i}" for i in range(n)]), static=True)
        colors = node_colors(self._serving) if self._serving and len(self._serving) == n else None
        labels = [f"uav {i}" if w.active[i] else f"uav {i} (done)" for i in range(n)]
        self.rec.log("world/uavs", rr.Points3D(pos, labels=labels, colors=colors, radii=np.full(n, 6.0)))
        if w.tick % _TRAJECTORY_EVERY_TICKS == 0 or w.completed:
            self._trail.append(pos.copy())
            strips = np.stack(self._trail, axis=1)  # (n_uav, n_points, 3)
            self.rec.log("world/trajectories", rr.LineStrips3D(list(strips), colors=colors, radii=0.8))
        for kind, ids in (
            ("collision", [f"{a}-{b}" for a, b in w.collisions]),
            ("no-fly entry", w.no_fly_entries),
            ("out of airspace", w.out_of_airspace),
            ("mission completed", w.completed),
        ):
            if ids:
                self.rec.log("events/world", rr.TextLog(f"tick {w.tick}: {kind}: {ids}", level="WARN"))

    def _on_net(self, n: NetworkState) -> None:
        self._ensure_info()
        self._at(n.tick)
        prev = self._serving
        self._serving = list(n.serving_node)
        rates = np.asarray(n.rate_bps, dtype=np.float64) / 1e6
        sinr = np.array([np.nan if s is None else s for s in n.sinr_db], dtype=np.float64)
        self.rec.log("metrics/rate_mbps", rr.Scalars(rates))
        self.rec.log("metrics/sinr_db", rr.Scalars(sinr))
        self.rec.log("metrics/haps_load_mbps", rr.Scalars([n.haps_load_bps / 1e6, n.haps_capacity_bps / 1e6]))
        if self.counts["net"] == 0:
            self.rec.log("metrics/haps_load_mbps", rr.SeriesLines(names=["load ℓ", "C_max"]), static=True)
        changed = [
            (m, None if prev is None or m >= len(prev) else prev[m], node)
            for m, node in enumerate(n.serving_node)
            if (prev is not None and (m >= len(prev) or prev[m] != node)) or (m < len(n.handover) and n.handover[m])
        ]
        for m, old, new in changed:
            self._handovers += 1
            self.rec.log("events/handover", rr.TextLog(f"tick {n.tick}: uav {m}: {_node(old)} → {_node(new)}"))
        self.rec.log("metrics/handovers", rr.Scalars([float(self._handovers)]))
        pos = self._positions
        if pos is not None and len(pos) == len(n.serving_node) and self._info is not None:
            # Node table: BSs 0..B-1 then the HAPS at row B, so node −1 indexes it as the last row.
            nodes = np.vstack([np.asarray(self._info.bs_positions_m, dtype=np.float64).reshape(-1, 3),
                               np.asarray(self._haps_display, dtype=np.float64)])  # fmt: skip
            idx = np.array([len(nodes) if s is None else s for s in n.serving_node], dtype=np.int64)
            ok = (idx >= -1) & (idx < len(nodes) - 1)
            ends = nodes[idx[ok]]  # (n_served, 3); −1 → the HAPS row
            strips = np.stack([pos[ok], ends], axis=1)  # (n_served, 2, 3)
            self.rec.log(
                "world/associations",
                rr.LineStrips3D(strips, colors=node_colors(self._serving)[ok], radii=0.4),
            )

    def _on_status(self, s: EpisodeStatus) -> None:
        self._at(s.tick)
        numeric = {k: float(v) for k, v in s.metrics.items() if isinstance(v, int | float) and not isinstance(v, bool)}
        for name, value in numeric.items():
            if np.isfinite(value):
                self.rec.log(f"metrics/episode/{_entity(name)}", rr.Scalars([value]))
        if s.state is not self._last_state or s.state in FINAL_STATES:
            level = "ERROR" if s.state is EpisodeState.failed else "INFO"
            text = f"tick {s.tick}/{s.total_ticks}: episode {s.state.value}" + (f" ({s.reason})" if s.reason else "")
            self.rec.log("events/status", rr.TextLog(text, level=level))
            self._last_state = s.state
        for ev in s.events:  # the sim repeats its recent events in every status: log each once
            if ev not in self._seen_events:
                self._seen_events.add(ev)
                self.rec.log("events/status", rr.TextLog(ev, level="WARN"))
        if s.state in FINAL_STATES:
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
    return "outage" if node is None else ("HAPS" if node == -1 else f"BS {node}")


def _entity(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name) or "_"
