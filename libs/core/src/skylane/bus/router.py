"""A Zenoh router in Python: the router session the local launcher opens, as a process of its own.

    python -m skylane.bus.router [--listen tcp/0.0.0.0:7447 ...]

For a deployment that cannot have the ``zenohd`` image (``compose.pyrouter.yaml`` runs it in a Skylane image
under the service name ``zenohd``, so every client's ``tcp/zenohd:7447`` reaches it): the same eclipse-zenoh
the services use, in router mode, no multicast scouting (as ``zenohd --no-multicast-scouting``). It routes
only; it serves no key of its own. Stops on SIGTERM / SIGINT.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from .session import Bus
from .settings import BusMode, BusSettings

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m skylane.bus.router", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--listen", action="append", metavar="ENDPOINT", help=f"endpoint to listen on (repeatable; {DEFAULT_LISTEN})"
    )
    args = ap.parse_args(argv)
    listen = args.listen or [DEFAULT_LISTEN]
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    bus = Bus(BusSettings(mode=BusMode.router, listen=listen, connect=[]), name="router")
    print(f"skylane router: zenoh router listening on {', '.join(listen)}", file=sys.stderr, flush=True)
    try:
        stop.wait()
    finally:
        bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
