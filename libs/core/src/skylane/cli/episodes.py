"""Running episodes from the command line: as separate processes (the default) or in one process."""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections.abc import Callable
from contextlib import AbstractContextManager, ExitStack
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from skylane.bus import Bus
from skylane.runtime.config import ConfigError
from skylane.schemas import EpisodeAck, EpisodeStart, EpisodeState, EpisodeStatus, ScenarioConfig, keys, scenarios

from .errors import CliError
from .scenario_input import load_scenario

__all__ = [
    "follow_episode",
    "load_scenario",
    "metrics_table",
    "new_episode_id",
    "run_episode",
    "run_over_bus",
    "set_inprocess_stack",
    "set_recorder",
]

console = Console()  # results (stdout: a table, or JSON with --json)
progress_console = Console(stderr=True)  # progress and notes (stderr: stdout stays parseable)

SUMMARY_ROWS = (
    ("transport_reward", "transportation reward (mean per UAV-tick)", "{:.4f}"),
    ("telecom_reward", "telecom reward WR (Mb/s, mean per UAV-tick)", "{:.3f}"),
    ("collision_rate", "collision rate (UAVs with a separation violation)", "{:.1%}"),
    ("collision_events", "collision events (pairs entering d_safe)", "{}"),
    ("handover_probability", "handover probability (per UAV-tick)", "{:.4f}"),
    ("avg_data_rate_mbps", "average data rate (Mb/s)", "{:.3f}"),
    ("haps_capacity_violation_pct", "HAPS capacity violations (% of ticks ℓ > C_max)", "{:.2f} %"),
    ("mission_completion", "mission completion", "{:.1%}"),
    ("no_fly_entries", "no-fly-zone entries (UAV-ticks)", "{}"),
    ("fallback_actions", "fallback actions (missed deadlines × UAVs)", "{}"),
    ("deadline_misses", "host deadline misses", "{}"),
    ("real_time_factor", "speed (× real time)", "{:.1f}"),
)


def metrics_table(summary: dict, title: str) -> Table:
    t = Table(title=title)
    t.add_column("metric")
    t.add_column("value", justify="right")
    for key, label, fmt in SUMMARY_ROWS:
        v = summary.get(key)
        t.add_row(label, "—" if v is None else fmt.format(v))
    outcomes = summary.get("decision_outcomes", {})
    for tier, counts in sorted(outcomes.items()):
        t.add_row(f"{tier} directives by outcome", ", ".join(f"{k}={v}" for k, v in sorted(counts.items())))
    for tier, lat in sorted(summary.get("latency_s", {}).items()):
        if lat.get("p50") is not None:
            t.add_row(f"{tier} latency p50 / p95 (ms)", f"{lat['p50'] * 1e3:.2f} / {lat['p95'] * 1e3:.2f}")
    return t


def run_over_bus(bus: Bus, start: EpisodeStart, progress: bool = True) -> EpisodeStatus:
    """Start an episode on the sim service, follow its status messages, return the final status."""
    done = threading.Event()
    final: list[EpisodeStatus] = []
    bar = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} ticks"),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        console=progress_console,
        disable=not progress,
    )
    task = bar.add_task(start.episode_id, total=start.scenario.n_ticks, info="")

    def on_status(st: EpisodeStatus, _key: str) -> None:
        info = ""
        if st.metrics:
            info = (
                f"rate {st.metrics.get('avg_data_rate_mbps', 0):.1f} Mb/s  "
                f"HO {st.metrics.get('handovers', 0)}  coll {st.metrics.get('collision_events', 0)}"
            )
        bar.update(task, completed=st.tick, info=info)
        if st.state not in (EpisodeState.queued, EpisodeState.running):
            final.append(st)
            done.set()

    sub = bus.subscribe(keys.status(start.episode_id), EpisodeStatus, on_status)
    try:
        with bar:
            ack = bus.request(keys.ctl("start"), start, EpisodeAck, 30.0)
            if not ack.accepted:
                raise typer.BadParameter(f"the sim refused the episode: {ack.detail}")
            while not done.wait(0.5):
                pass
    finally:
        sub.undeclare()  # one subscriber (and its Zenoh thread) per episode would outlive it
    return final[0]


#: The in-process deployment (every tier on one session in this process): ``factory(data_dir)`` returns a
#: context manager whose value is the shared :class:`Bus`, with the memory database in ``data_dir``. The lab
#: plugin provides it (``skylane.lab.cli.inprocess_bus``); without the lab, ``--inprocess`` says what to install.
_inprocess_stack: Callable[[Path], AbstractContextManager[Bus]] | None = None

#: The episode recorder behind ``--record`` / ``--viewer``: ``factory(bus, start, rrd_path, viewer)`` returns a
#: context manager entered before the episode starts (so it hears every message) and left after its final
#: status (the file is complete then); its value is a dict with ``rrd`` and, with ``viewer``, ``viewer_url``.
#: The lab plugin provides it (``skylane.lab.recording``: the gateway's recorder; the core CLI never imports a
#: service).
_recorder: Callable[[Bus, EpisodeStart, Path, bool], AbstractContextManager[dict]] | None = None


def set_inprocess_stack(factory: Callable[[Path], AbstractContextManager[Bus]]) -> None:
    global _inprocess_stack
    _inprocess_stack = factory


def set_recorder(factory: Callable[[Bus, EpisodeStart, Path, bool], AbstractContextManager[dict]]) -> None:
    global _recorder
    _recorder = factory


def follow_episode(
    bus: Bus, start: EpisodeStart, progress: bool = True, record: Path | None = None, viewer: bool = False
) -> EpisodeStatus:
    """:func:`run_over_bus`, recorded to ``record`` (a Rerun .rrd) and served to a live web viewer when asked."""
    if record is None and not viewer:
        return run_over_bus(bus, start, progress)
    if _recorder is None:
        raise typer.BadParameter("--record and --viewer need the lab package (pip install -e libs/lab; make install)")
    path = record if record is not None else Path(start.runs_dir) / start.episode_id / "recording.rrd"
    with _recorder(bus, start, path, viewer) as info:
        if info.get("viewer_url"):
            progress_console.print(f"viewer: {info['viewer_url']}", soft_wrap=True, markup=False, highlight=False)
        st = run_over_bus(bus, start, progress)
    progress_console.print(
        f"recording: {path}   (open it again with: rerun {path})", soft_wrap=True, markup=False, highlight=False
    )
    return st


def new_episode_id(prefix: str) -> str:
    return f"{prefix}-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}"


def run_episode(
    scenario: ScenarioConfig,
    *,
    inprocess: bool,
    runs_dir: Path,
    episode_id: str | None = None,
    replicas: int = 1,
    progress: bool = True,
    data_dir: Path | None = None,
    record: Path | None = None,
    viewer: bool = False,
) -> EpisodeStatus:
    """Run ``scenario`` to its end. The stack's memory database lives in ``data_dir`` (default:
    ``RUNS_DIR/<episode>/memory/``, so an episode never shares a running stack's database), in processes and
    in-process alike. ``record``: write the episode's Rerun recording there; ``viewer``: also serve it live to
    the Rerun web viewer (the link goes to stderr; the recording then defaults to
    ``RUNS_DIR/<episode>/recording.rrd``)."""
    from skylane.launcher import EPISODE_SERVICES, Launcher

    ep = episode_id or new_episode_id(scenario.name)
    start = EpisodeStart(episode_id=ep, scenario=scenario, runs_dir=str(runs_dir))
    if record is not None and record.is_dir():
        raise typer.BadParameter(f"--record {record} is a directory; name the .rrd file to write")
    data = data_dir or runs_dir / ep / "memory"
    if inprocess:
        if _inprocess_stack is None:
            raise typer.BadParameter("--inprocess needs the lab package (pip install -e libs/lab, or make install)")
        with ExitStack() as stack:
            try:
                bus = stack.enter_context(_inprocess_stack(data))
            except ConfigError as exc:  # a service that cannot start (e.g. a data directory another stack holds)
                raise CliError(str(exc)) from None
            progress_console.print(f"every tier in this process   data: {data}/")
            return follow_episode(bus, start, progress, record, viewer)
    import socket

    with socket.socket() as s:  # a free loopback port, so a demo never collides with a running stack
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    launcher = Launcher(
        services=EPISODE_SERVICES,
        router_endpoint=f"tcp/127.0.0.1:{port}",
        log_dir=runs_dir / "logs" / ep,
        replicas={"uav-agent": replicas},
        data_dir=data,
        runs_dir=runs_dir,
    )
    with launcher:
        progress_console.print(
            f"{len(launcher.children)} service processes live on tcp/127.0.0.1:{port}   data: {launcher.data_dir}/"
        )
        return follow_episode(launcher.bus, start, progress, record, viewer)


def register(app: typer.Typer) -> None:
    episode = typer.Typer(help="Run episodes.", no_args_is_help=True)
    app.add_typer(episode, name="episode")

    @episode.command("run")
    def run_cmd(
        scenario: str = typer.Argument("default", help="A shipped scenario name or a YAML file."),
        inprocess: bool = typer.Option(False, help="All tiers in this process on one session."),
        seed: int | None = typer.Option(None, help="Override the scenario's seed."),
        n_uavs: int | None = typer.Option(None, min=1, help="Override M (UAVs, ≥ 1)."),
        duration_s: float | None = typer.Option(
            None, help="Override the flight time, seconds (> 0, a whole number of ticks)."
        ),
        sets: list[str] = typer.Option(
            [],
            "--set",
            metavar="KEY=VALUE",
            help="Override any scenario field, dotted, the value read as YAML; repeatable "
            "(e.g. --set agents.edge.backend=ollama --set haps.enabled=false). Applied after the flags above.",
        ),
        runs_dir: Path = typer.Option(Path("runs"), help="Artifacts go to RUNS_DIR/<episode>/."),
        data_dir: Path | None = typer.Option(
            None,
            help="The stack's data directory (its memory database, DATA_DIR/memory.sqlite3), in processes and "
            "with --inprocess. Default: RUNS_DIR/<episode>/memory/, fresh per episode. Name a directory to keep "
            "memory across episodes; a directory a running stack holds is refused.",
        ),
        episode_id: str | None = typer.Option(None, help="Episode id (default: generated)."),
        replicas: int = typer.Option(1, min=1, help="uav-agent host processes."),
        record: Path | None = typer.Option(
            None,
            "--record",
            metavar="FILE.rrd",
            help="Write the episode's Rerun recording (3D scene, per-UAV series, events) to this file; open it "
            "with `rerun FILE.rrd`.",
        ),
        viewer: bool = typer.Option(
            False,
            "--viewer",
            help="Serve the episode live to the Rerun web viewer on loopback (its link goes to stderr) and record "
            "it (to --record, default RUNS_DIR/<episode>/recording.rrd). Watch with --set mode=realtime.",
        ),
        as_json: bool = typer.Option(False, "--json", help="Print the final metrics as JSON (progress: stderr)."),
    ) -> None:
        """Run one episode and print its metrics."""
        sc = load_scenario(scenario, {"seed": seed, "n_uavs": n_uavs, "duration_s": duration_s}, sets)
        st = run_episode(
            sc,
            inprocess=inprocess,
            runs_dir=runs_dir,
            episode_id=episode_id,
            replicas=replicas,
            data_dir=data_dir,
            record=record,
            viewer=viewer,
        )
        if as_json:
            typer.echo(json.dumps(st.metrics, indent=2))
        else:
            console.print(metrics_table(st.metrics, f"{st.episode_id}: {st.state.value} ({st.reason})"))
            console.print(f"artifacts: {runs_dir / st.episode_id}/ (metrics.json, ticks.csv)")
        if st.state is not EpisodeState.completed:
            raise typer.Exit(1)

    @app.command()
    def demo(
        runs_dir: Path = typer.Option(Path("runs"), help="Artifacts go to RUNS_DIR/<episode>/."),
    ) -> None:
        """The main job: the default scenario (M = 10, 60 s, lockstep, rule-based reasoners) with every
        tier in its own process over Zenoh; prints the episode's metrics."""
        sc = scenarios.load("default")
        console.print(
            f"[bold]Skylane demo[/bold]: scenario '{sc.name}' — M = {sc.n_uavs}, {sc.duration_s:g} s, "
            f"{sc.mode.value}, physics {sc.sim.backend.value}, reasoners: rule-based (no LLM)"
        )
        st = run_episode(sc, inprocess=False, runs_dir=runs_dir, episode_id=new_episode_id("demo"))
        console.print(metrics_table(st.metrics, f"{st.episode_id}: {st.state.value} ({st.reason})"))
        console.print(f"artifacts: {runs_dir / st.episode_id}/ (metrics.json, ticks.csv)")
        if st.state is not EpisodeState.completed:
            raise typer.Exit(1)
