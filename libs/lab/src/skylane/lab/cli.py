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


def register(app: typer.Typer) -> None:
    """Entry point: add ``skylane lab`` to the core CLI and provide the in-process deployment."""
    from skylane.cli import episodes

    from .train import app as train_app

    episodes.set_inprocess_stack(inprocess_bus)
    lab.add_typer(train_app, name="train")
    app.add_typer(lab, name="lab")
