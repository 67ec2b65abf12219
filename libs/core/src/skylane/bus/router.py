"""A Zenoh router in Python: the router session the local launcher opens, as a process of its own.

    python -m skylane.bus.router [--listen tcp/0.0.0.0:7447 ...] [--connect tcp/central:7447 ...]
    python -m skylane.bus.router --config zenoh-router.json

For a deployment that cannot have the ``zenohd`` image (``compose.pyrouter.yaml`` runs it in a Skylane image
under the service name ``zenohd``, so every client's ``tcp/zenohd:7447`` reaches it): the same eclipse-zenoh
the services use, in router mode, no multicast scouting (as ``zenohd --no-multicast-scouting``). ``--connect``
(or ``SKYLANE_ROUTER_CONNECT``, comma-separated; empty: none) meshes it with other routers, as ``zenohd -e``
does (``compose.edge.yaml``); ``--config`` takes a whole Zenoh JSON5 file instead (TLS, authentication,
access control: docs/deploy/). It routes only; it serves no key of its own. Stops on SIGTERM / SIGINT.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

from .session import Bus
from .settings import BusMode, BusSettings

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"
#: Routers to dial when ``--connect`` is not given: comma-separated endpoints, empty for none.
CONNECT_ENV = "SKYLANE_ROUTER_CONNECT"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m skylane.bus.router", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help=f"endpoint to listen on (repeatable; {DEFAULT_LISTEN})"
    )
    ap.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"another router to mesh with (repeatable; default ${CONNECT_ENV}, comma-separated, else none)",
    )
    ap.add_argument("--config", type=Path, metavar="FILE", help="a Zenoh JSON5 config (mode router); wins over both")
    args = ap.parse_args(argv)
    if args.config is not None:
        if args.listen or args.connect:
            ap.error("--config names its own endpoints: give either --config or --listen/--connect")
        if not args.config.is_file():
            ap.error(f"--config {args.config}: no such file")
        settings = BusSettings(mode=BusMode.router, config_file=args.config)
        where = f"config {args.config}"
    else:
        listen = args.listen or [DEFAULT_LISTEN]
        connect = args.connect or [e.strip() for e in os.environ.get(CONNECT_ENV, "").split(",") if e.strip()]
        settings = BusSettings(mode=BusMode.router, listen=listen, connect=connect)
        where = f"listening on {', '.join(listen)}" + (f", meshed with {', '.join(connect)}" if connect else "")
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    bus = Bus(settings, name="router")
    print(f"skylane router: zenoh router {where}", file=sys.stderr, flush=True)
    try:
        stop.wait()
    finally:
        bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
