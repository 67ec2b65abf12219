"""``skylane lab …``: the lab's commands, registered into the core CLI as a plugin (entry point group
``skylane.cli``), plus the in-process deployment behind ``skylane episode run --inprocess``."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import typer

from skylane.bus import Bus

lab = typer.Typer(
    help="Research on the whole stack: methods, experiments, sweeps, reports, training.", no_args_is_help=True
)


@contextmanager
def inprocess_bus() -> Iterator[Bus]:
    """Every episode service in this process on one session; yields the session."""
    from .stack import InProcessStack

    with InProcessStack() as stack:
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


def register(app: typer.Typer) -> None:
    """Entry point: add ``skylane lab`` to the core CLI and provide the in-process deployment."""
    from skylane.cli import episodes

    from .train import app as train_app

    episodes.set_inprocess_stack(inprocess_bus)
    lab.add_typer(train_app, name="train")
    app.add_typer(lab, name="lab")
