"""``skylane``: run the stack locally, inspect it, export the contract.

Subcommands of other packages (the lab's ``skylane lab …``) are plugins found through entry points
(:data:`PLUGIN_GROUP`), so this package needs none of their dependencies.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from skylane.bus import DEFAULT_ROUTER_ENDPOINT, Bus, BusSettings, LiveSet
from skylane.schemas import HealthQuery, HealthReport, keys

app = typer.Typer(
    help="Skylane: hierarchical LLM-driven UAV control over HAPS and terrestrial BSs.", no_args_is_help=True
)
console = Console()


def health_table(reports: list[HealthReport], alive: list[str]) -> Table:
    t = Table(title="Skylane services")
    for col in ("service", "instance", "status", "pid", "uptime s", "in", "out", "rejected", "errors"):
        t.add_column(col)
    seen = set()
    for r in reports:
        seen.add(keys.alive(r.service, r.instance))
        t.add_row(
            r.service,
            r.instance,
            r.status.value,
            str(r.pid),
            f"{r.uptime_s:.1f}",
            str(r.messages_in),
            str(r.messages_out),
            str(r.rejected),
            str(r.errors),
        )
    for k in alive:
        if k not in seen:
            svc, inst = keys.parse_alive(k)
            t.add_row(svc, inst, "no health answer", "", "", "", "", "", "")
    return t


def _replicas(spec: list[str]) -> dict[str, int]:
    out = {}
    for s in spec:
        name, _, n = s.partition("=")
        if not n.isdigit() or int(n) < 1:
            raise typer.BadParameter(f"--replicas takes SERVICE=N with N ≥ 1, got {s!r}")
        out[name] = int(n)
    return out


@app.command()
def up(
    router: str = typer.Option(DEFAULT_ROUTER_ENDPOINT, help="Endpoint the launcher's router listens on."),
    services: str = typer.Option("", help="Comma-separated subset of services (default: all six)."),
    replicas: list[str] = typer.Option([], help="SERVICE=N, e.g. uav-agent=2."),
    log_dir: Path = typer.Option(Path("runs/logs"), help="One log file per service instance."),
    once: bool = typer.Option(False, help="Print health and stop instead of waiting for Ctrl-C."),
) -> None:
    """Start every service as its own process, wait until each is live, and keep them up until Ctrl-C."""
    from skylane.launcher import SERVICES, Launcher, run_until_signal

    chosen = tuple(s for s in services.split(",") if s) or SERVICES
    unknown = set(chosen) - set(SERVICES)
    if unknown:
        raise typer.BadParameter(f"unknown services {sorted(unknown)}; known: {', '.join(SERVICES)}")
    launcher = Launcher(services=chosen, router_endpoint=router, log_dir=log_dir, replicas=_replicas(replicas))

    def ready(lz: Launcher) -> None:
        assert lz.bus is not None
        console.print(health_table(lz.health(), lz.bus.alive(keys.alive_all())))
        console.print(f"router: {router}   logs: {log_dir}/")
        if not once:
            console.print("[bold]stack is up[/bold] — Ctrl-C stops every service")

    if once:
        with launcher:
            ready(launcher)
        console.print("all services stopped")
        return
    raise typer.Exit(run_until_signal(launcher, ready))


@app.command()
def status(
    connect: str = typer.Option(DEFAULT_ROUTER_ENDPOINT, help="Router (or peer) endpoint to join."),
    as_json: bool = typer.Option(False, "--json", help="Print the health reports as JSON."),
) -> None:
    """List live services with their health."""
    with Bus(BusSettings(mode="client", connect=[connect]), name="status") as bus:
        live = LiveSet(bus).start()
        live.wait_for(lambda ks: False, 0.5)  # let the subscriber's history arrive
        alive = live.snapshot()
        reports = [
            r
            for _, r in bus.request_all(keys.health_all(), HealthQuery(), HealthReport, 2.0)
            if isinstance(r, HealthReport)
        ]
    if as_json:
        typer.echo(json.dumps([r.model_dump(mode="json") for r in reports], indent=2))
    else:
        console.print(health_table(sorted(reports, key=lambda r: (r.service, r.instance)), alive))


@app.command()
def schemas(check: bool = typer.Option(False, help="Fail if schemas/json is stale instead of writing it.")) -> None:
    """Export the message contract as JSON Schema files (schemas/json)."""
    from skylane.schemas.export import main

    raise typer.Exit(main(["--check"] if check else []))


#: Entry-point group of CLI plugins: each entry is a callable ``register(app: typer.Typer)``. The lab
#: (``skylane-lab``) registers ``skylane lab …`` and the in-process deployment this way, so this package
#: never imports it and a service image without the lab still has a working ``skylane``.
PLUGIN_GROUP = "skylane.cli"


def _register_optional() -> None:
    from importlib.metadata import entry_points

    from . import episodes

    episodes.register(app)
    for ep in entry_points(group=PLUGIN_GROUP):
        ep.load()(app)


_register_optional()
