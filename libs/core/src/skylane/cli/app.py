"""``skylane``: run the stack locally, inspect it, export the contract.

Subcommands of other packages (the lab's ``skylane lab …``) are plugins found through entry points
(:data:`PLUGIN_GROUP`), so this package needs none of their dependencies.
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from skylane.bus import DEFAULT_ROUTER_ENDPOINT, Bus, BusError, BusSettings, LiveSet
from skylane.runtime.version import code_version
from skylane.schemas import HealthQuery, HealthReport, keys

from . import scenarios_cmd
from .errors import DEBUG_KEY, CliError, ShortErrors

app = typer.Typer(
    cls=ShortErrors,
    help="Skylane: hierarchical LLM-driven UAV control over HAPS and terrestrial BSs.",
    no_args_is_help=True,
)
app.add_typer(scenarios_cmd.app, name="scenarios")
console = Console()

#: How long ``skylane status`` tries to reach the router before it says there is no stack, seconds.
STATUS_CONNECT_TIMEOUT_S = 2.0


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"skylane {code_version().label}")
        raise typer.Exit()


@app.callback()
def main(
    ctx: typer.Context,
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print the version and git commit, exit."
    ),
    debug: bool = typer.Option(
        False, "--debug", help="Show the traceback of an error (default: one or two lines; or SKYLANE_DEBUG=1)."
    ),
) -> None:
    ctx.meta[DEBUG_KEY] = debug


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
    data_dir: Path = typer.Option(
        Path("runs/memory"),
        help="This stack's data directory: its memory database (DATA_DIR/memory.sqlite3), kept across episodes "
        "and restarts. One stack per directory: a second stack on it stops at start, naming it.",
    ),
    once: bool = typer.Option(False, help="Print health and stop instead of waiting for Ctrl-C."),
) -> None:
    """Start every service as its own process, wait until each is live, and keep them up until Ctrl-C."""
    from skylane.launcher import SERVICES, Launcher, run_until_signal

    chosen = tuple(s for s in services.split(",") if s) or SERVICES
    unknown = set(chosen) - set(SERVICES)
    if unknown:
        raise typer.BadParameter(f"unknown services {sorted(unknown)}; known: {', '.join(SERVICES)}")
    env: dict[str, str] = {}
    token_note = "from $SKYLANE_GATEWAY_AUTH_TOKEN"
    if "gateway" in chosen and not os.environ.get("SKYLANE_GATEWAY_AUTH_TOKEN", "").strip():
        # Generated here (not by the gateway) so that it can be printed: a local stack's console is its owner's.
        token = env["SKYLANE_GATEWAY_AUTH_TOKEN"] = secrets.token_urlsafe(24)
        token_note = f"{token}   (generated for this stack; set SKYLANE_GATEWAY_AUTH_TOKEN to choose one)"
    launcher = Launcher(
        services=chosen,
        router_endpoint=router,
        log_dir=log_dir,
        data_dir=data_dir,
        env=env,
        replicas=_replicas(replicas),
    )

    def ready(lz: Launcher) -> None:
        assert lz.bus is not None
        reports = lz.health()
        console.print(health_table(reports, lz.bus.alive(keys.alive_all())))
        console.print(f"router: {router}   logs: {log_dir}/   data: {data_dir}/")
        for line in where_things_are(reports, token_note):
            console.print(line, highlight=False, soft_wrap=True)
        if not once:
            console.print("[bold]stack is up[/bold] — Ctrl-C stops every service")

    if once:
        with launcher:
            ready(launcher)
        console.print("all services stopped")
        return
    raise typer.Exit(run_until_signal(launcher, ready))


def where_things_are(reports: list[HealthReport], token_note: str) -> list[str]:
    """The lines ``skylane up`` prints under the table: API, its docs, the viewer and the token (from the
    gateway's health report; nothing when no gateway runs)."""
    gw = next((r for r in reports if r.service == "gateway"), None)
    if gw is None or not gw.detail.get("url"):
        return []
    url = gw.detail["url"]
    viewer = gw.detail.get("viewer_url") or "off (SKYLANE_GATEWAY_RERUN_WEB_PORT unset)"
    return [
        f"API:    {url}        (uvicorn; GET {url}/health)",
        f"docs:   {url}/docs   (OpenAPI, works offline)",
        f"viewer: {viewer}   (an episode's link: GET {url}/episodes/<id>/viewer)",
        f"token:  {token_note}",
    ]


@app.command()
def status(
    connect: str = typer.Option(DEFAULT_ROUTER_ENDPOINT, help="Router (or peer) endpoint to join."),
    as_json: bool = typer.Option(
        False, "--json", help="Print the health reports as JSON (each with alive: its liveliness token is up)."
    ),
) -> None:
    """List live services with their health (exit 1 when no stack answers)."""
    settings = BusSettings(mode="client", connect=[connect], connect_timeout_s=STATUS_CONNECT_TIMEOUT_S)
    try:
        bus = Bus(settings, name="status")
    except BusError:
        raise CliError(
            f"no stack at {connect} (nothing answered within {STATUS_CONNECT_TIMEOUT_S:g} s)\n"
            "  start one with: skylane up   (or point at yours: skylane status --connect tcp/HOST:PORT)"
        ) from None
    with bus:
        live = LiveSet(bus).start()
        live.wait_for(lambda ks: False, 0.5)  # let the subscriber's history arrive
        alive = live.snapshot()
        reports = [
            r
            for _, r in bus.request_all(keys.health_all(), HealthQuery(), HealthReport, 2.0)
            if isinstance(r, HealthReport)
        ]
    if not reports and not alive:
        raise CliError(
            f"a router answers at {connect}, but no Skylane service is live there\n"
            "  start the services with: skylane up"
        )
    if as_json:
        # alive: the service's liveliness token is up, which it declares last, once it answers everything
        # (a health report alone may come from a service still starting: compose's healthchecks need both)
        rows = [{**r.model_dump(mode="json"), "alive": keys.alive(r.service, r.instance) in alive} for r in reports]
        typer.echo(json.dumps(rows, indent=2))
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
