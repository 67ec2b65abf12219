"""The recorder behind ``skylane episode run --record FILE.rrd`` and ``--viewer``: the gateway's
:class:`~skylane.gateway.recorder.EpisodeRecorder` on the CLI's own bus (in processes or in-process), and for
``--viewer`` its live gRPC stream plus the Rerun web viewer on loopback ports, linked the way the gateway's
``GET /episodes/{id}/viewer`` links them. The core CLI calls it through ``skylane.cli.episodes.set_recorder``
(it never imports a service); the lab registers it."""

from __future__ import annotations

import logging
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import quote

from skylane.bus import Bus
from skylane.schemas import EpisodeStart

log = logging.getLogger("skylane.lab.recording")

#: Seconds the recorder waits, once the CLI has the final status, for the sim's last messages.
FINAL_WAIT_S = 5.0

_web_viewer_port: int | None = None  # the SDK's web viewer is process-wide: start it once


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def web_viewer_port() -> int:
    """The Rerun web viewer's port in this process (started on a free port the first time)."""
    global _web_viewer_port
    if _web_viewer_port is None:
        import rerun as rr

        port = _free_port()
        rr.serve_web_viewer(web_port=port, open_browser=False)
        _web_viewer_port = port
    return _web_viewer_port


@contextmanager
def episode_recording(bus: Bus, start: EpisodeStart, rrd_path: Path, viewer: bool) -> Iterator[dict]:
    """Record episode ``start`` from ``bus`` into ``rrd_path`` while the block runs (enter it before the episode
    starts); with ``viewer``, serve it live: the value's ``viewer_url`` opens the web viewer on the stream.
    Leaving the block waits up to :data:`FINAL_WAIT_S` for the final status, then closes the file."""
    from skylane.gateway.recorder import EpisodeRecorder

    grpc_port = _free_port() if viewer else None
    rec = EpisodeRecorder(bus, start.episode_id, rrd_path, grpc_port=grpc_port, scenario=start.scenario).start()
    info: dict = {"rrd": str(rrd_path)}
    try:
        if viewer and rec.grpc_url is not None:
            info["viewer_url"] = f"http://127.0.0.1:{web_viewer_port()}/?url={quote(rec.grpc_url, safe='')}"
        yield info
    finally:
        if not rec.wait_finished(FINAL_WAIT_S):
            log.warning("no final status reached the recorder", extra={"episode": start.episode_id})
        rec.close()
        info["errors"] = rec.errors
