"""``skylane lab …``: the lab's commands, registered into the core CLI as a plugin (entry point group
``skylane.cli``), plus the in-process deployment behind ``skylane episode run --inprocess``."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import typer
import typer.core
import typer.main

from skylane.bus import Bus

lab = typer.Typer(
    help="Research on the whole stack: methods, experiments, sweeps, reports, training.", no_args_is_help=True
)


@contextmanager
def inprocess_bus(data_dir: Path | None = None) -> Iterator[Bus]:
    """Every episode service in this process on one session; yields the session. ``data_dir``: the memory
    database's directory (DATA_DIR/memory.sqlite3; default: the memory-store's own default)."""
    from .stack import InProcessStack

    overrides = {"memory-store": {"db_path": str(Path(data_dir) / "memory.sqlite3")}} if data_dir else {}
    with InProcessStack(settings_overrides=overrides) as stack:
        assert stack.bus is not None
        yield stack.bus


@lab.command("methods")
def methods_cmd() -> None:
    """List the methods an experiment can compare, with what each changes."""
    from skylane.schemas import scenarios

    from . import methods

    methods.validate_catalogue()
    sc = scenarios.load("default")
    for m in methods.CATALOGUE.values():
        typer.echo(f"{m.name}  [{m.kind.value}]  {m.label_for(sc)}")
        typer.echo(f"    {m.description}")
        typer.echo(f"    changes: {m.changes()}; memory: {m.memory.value}")
    for name, note in methods.PLANNED.items():
        if name not in methods.CATALOGUE:
            typer.echo(f"{name}  [planned]  {note}")
    typer.echo("(labels shown for the default scenario's reasoners; '{reasoner}' follows each experiment's scenario)")
    typer.echo(
        "(every method with a learned policy also runs as <name>-learn: learning within each episode from its "
        "checkpoint, and <name>-carried: one learner carried across the cell's episodes, a serial chain in seed "
        "order; skylane.lab.learning)"
    )


class _SweepCommand(typer.core.TyperCommand):
    """``--ray`` takes an optional ADDRESS: bare ``--ray`` (next token not an address) means a local cluster."""

    def parse_args(self, ctx, args: list[str]) -> list[str]:
        out = []
        for i, a in enumerate(args):
            nxt = args[i + 1] if i + 1 < len(args) else None
            if a == "--ray" and not (nxt is not None and (nxt == "auto" or ":" in nxt)):
                a = "--ray=local"
            out.append(a)
        return super().parse_args(ctx, out)


@lab.command("sweep", cls=_SweepCommand)
def sweep_cmd(
    experiment: str = typer.Argument(..., help="Shipped experiment name (smoke, paper-fig9, …) or a YAML file."),
    episodes: int | None = typer.Option(None, "--episodes", min=1, help="Episodes per (method, M) cell."),
    workers: int = typer.Option(2, "--workers", min=1, help="Episodes at a time (worker processes / Ray CPUs)."),
    results: Path | None = typer.Option(None, "--results", help="Results folder (default: results/<experiment>)."),
    methods_: str | None = typer.Option(None, "--methods", help="Comma-separated subset of the experiment's methods."),
    ray: str | None = typer.Option(
        None,
        "--ray",
        help="Run as Ray tasks: bare --ray starts a local cluster; --ray ADDRESS joins one (auto, host:port).",
    ),
    allow_mixed_versions: bool = typer.Option(
        False, "--allow-mixed-versions", help="Resume results written by another code version."
    ),
    quiet: bool = typer.Option(False, "--quiet", help="No progress on stderr."),
) -> None:
    """Run every episode of EXPERIMENT (methods × densities × seeds); resumes what a previous run left."""
    import json

    from . import experiments as xp
    from .sweep import SweepError, run_sweep

    try:
        exp = xp.load(experiment)
        if episodes is not None:
            exp = exp.model_copy(update={"episodes": episodes})
            exp = xp.Experiment.model_validate(exp.model_dump())
        exp = exp.select(methods_.split(",") if methods_ else None)
        res = run_sweep(
            exp,
            results=results,
            workers=workers,
            ray=ray is not None,
            ray_address=None if ray in (None, "local") else ray,
            allow_mixed_versions=allow_mixed_versions,
            progress=not quiet,
        )
    except (xp.ExperimentError, SweepError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(json.dumps(res.to_dict(), indent=2))
    if res.failed_episodes:
        raise typer.Exit(1)


@lab.command("warmup")
def warmup_cmd(
    experiment: str = typer.Argument(..., help="Shipped experiment name or a YAML file."),
    results: Path | None = typer.Option(None, "--results", help="Results folder (default: results/<experiment>)."),
    workers: int = typer.Option(2, "--workers", min=1, help="Densities built at a time."),
) -> None:
    """Build the fixed warm-up memory of every density of EXPERIMENT (a sweep builds missing ones itself)."""
    import json

    from . import experiments as xp
    from . import methods
    from .sweep import PoolExecutor, Progress, SweepError, _warm_up, plan, results_dir_for

    try:
        exp = xp.load(experiment)
        exp = exp.select([m for m in exp.methods if m in methods.CATALOGUE])  # planned ones are not run
        rdir = results_dir_for(exp, results)
        tasks = [t for t in plan(exp, rdir) if t.seed_index == 0]
        ex = PoolExecutor(min(workers, len({t.n_uavs for t in tasks}) or 1))
        try:
            out = _warm_up(exp, rdir, tasks, ex, Progress(exp.name, 0, 0))
        finally:
            ex.close()
    except (xp.ExperimentError, SweepError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(json.dumps({str(k): v for k, v in sorted(out.items())}, indent=2))


@lab.command("report")
def report_cmd(
    results_dir: Path = typer.Argument(..., help="A sweep's results folder (holding episodes.jsonl)."),
    out: Path | None = typer.Option(None, "--out", help="Output folder [default: DIR/report]."),
) -> None:
    """CSVs with 95 % CIs, the paper's figures and the claims summary (summary.md) of a sweep's results."""
    from .report import build_report
    from .results import ReportError

    try:
        rep = build_report(results_dir, out)
    except ReportError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    for p in rep.written:
        typer.echo(str(p))
    for name, why in rep.skipped.items():
        typer.echo(f"{name}: not drawn ({why})", err=True)


class _LazyTrainGroup(typer.core.TyperGroup):
    """``skylane lab train …``, loaded only when used: the training module imports torch (seconds), which no
    other ``skylane`` command should pay for (``skylane status`` must answer within 5 s)."""

    def _real(self):
        from .train import app as train_app

        return typer.main.get_group(train_app)

    def list_commands(self, ctx):
        return self._real().list_commands(ctx)

    def get_command(self, ctx, name):
        return self._real().get_command(ctx, name)


train_lazy = typer.Typer(
    cls=_LazyTrainGroup,
    help="Train the learned policies (tele-ddqn, ddqn-joint, envelope-morl) and plot Fig. 8.",
    no_args_is_help=True,
)


def register(app: typer.Typer) -> None:
    """Entry point: add ``skylane lab`` to the core CLI and provide the in-process deployment and the episode
    recorder (``episode run --record/--viewer``)."""
    from skylane.cli import episodes

    from .recording import episode_recording

    episodes.set_inprocess_stack(inprocess_bus)
    episodes.set_recorder(episode_recording)
    lab.add_typer(train_lazy, name="train")
    app.add_typer(lab, name="lab")
