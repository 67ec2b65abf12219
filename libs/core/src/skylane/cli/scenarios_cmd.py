"""``skylane scenarios``: the shipped scenarios, listed, and one shown as the YAML it is run with."""

from __future__ import annotations

import json

import typer
import yaml
from rich.console import Console
from rich.table import Table

from skylane.schemas import scenarios

from .scenario_input import load_scenario

app = typer.Typer(help="The shipped scenarios: list them, show one.", invoke_without_command=True)
console = Console()


@app.callback()
def list_scenarios(
    ctx: typer.Context,
    as_json: bool = typer.Option(False, "--json", help="One JSON object per scenario."),
) -> None:
    """List the shipped scenarios (skylane scenarios show NAME prints one in full)."""
    if ctx.invoked_subcommand is not None:
        return
    rows = [scenarios.load(n) for n in scenarios.names()]
    if as_json:
        keep = ("name", "description", "n_uavs", "duration_s", "mode", "seed")
        typer.echo(json.dumps([sc.model_dump(mode="json", include=set(keep)) for sc in rows], indent=2))
        return
    t = Table(title="Shipped scenarios (skylane episode run NAME; skylane scenarios show NAME)")
    widest = max(len(sc.name) for sc in rows)
    t.add_column("name", no_wrap=True, min_width=widest)
    for col, width in (("M", 4), ("duration s", 10), ("mode", 9), ("edge / HAPS", 15)):
        t.add_column(col, no_wrap=True, min_width=width)
    t.add_column("description", overflow="fold")
    for sc in rows:
        tiers = f"{sc.agents.edge.backend.value} / {sc.haps.llm.backend.value}"
        t.add_row(sc.name, str(sc.n_uavs), f"{sc.duration_s:g}", sc.mode.value, tiers, sc.description)
    console.print(t)


@app.command("show")
def show(
    name: str = typer.Argument(..., help="A shipped scenario name, or a YAML file."),
    sets: list[str] = typer.Option([], "--set", metavar="KEY=VALUE", help="Show it with these overrides."),
    full: bool = typer.Option(True, help="Every field with its value (--no-full: the file's own fields only)."),
) -> None:
    """Print a scenario as YAML: what `skylane episode run NAME` runs (a valid scenario file to copy)."""
    if full or sets:
        data = load_scenario(name, None, sets).model_dump(mode="json")
    else:
        load_scenario(name)  # validated all the same
        data = yaml.safe_load((scenarios.DIR / f"{name}.yaml").read_text())
    typer.echo(yaml.safe_dump(data, sort_keys=False, allow_unicode=True), nl=False)
