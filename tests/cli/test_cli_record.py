"""``skylane episode run --record FILE.rrd`` / ``--viewer`` (issue 17, defect 7: a CLI user gets the visualization
too) and ``--inprocess`` honouring ``--data-dir`` (the lab's in-process stack used the checkout's runs/memory)."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import threading
from pathlib import Path
from urllib.parse import unquote, urlparse

import httpx
import pytest
import rerun as rr

from skylane.memory_store.store import MemoryStore

REPO = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "skylane.cli"]
SHORT = ["episode", "run", "default", "--n-uavs", "2", "--duration-s", "1"]


def cli_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SKYLANE_")}
    return {**env, "COLUMNS": "200", "TERM": "dumb"}


def cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    """``skylane ARGS`` run from the checkout without this environment's SKYLANE_* variables; its output as text."""
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout, env=cli_env(), cwd=REPO)


def world_ticks(path: Path) -> list[int]:
    reader = rr.chunk.RrdReader(str(path))
    out: list[int] = []
    for c in reader.stream().filter(content="/world/uavs").to_chunks():
        if c.entity_path == "/world/uavs":
            rb = c.to_record_batch()
            if "Points3D:positions" in rb.schema.names:
                out.extend(rb.column("tick").to_pylist())
    return sorted(out)


def test_inprocess_records_and_uses_the_data_dir(tmp_path: Path) -> None:
    runs, data, rrd = tmp_path / "runs", tmp_path / "data", tmp_path / "out" / "ep.rrd"
    args = [*SHORT, "--inprocess", "--runs-dir", str(runs), "--data-dir", str(data), "--record", str(rrd)]
    out = cli(*args, "--episode-id", "rec-a", "--json")
    assert out.returncode == 0, out.stderr[-3000:]
    assert json.loads(out.stdout)["ticks"] == 20  # --json stays parseable with a recorder on
    assert f"recording: {rrd}" in out.stderr and f"data: {data}/" in out.stderr
    (entry,) = rr.chunk.RrdReader(str(rrd)).recordings()
    assert (entry.application_id, entry.recording_id) == ("skylane", "rec-a")
    assert world_ticks(rrd) == list(range(20)), "every tick of the episode is in the recording"
    assert (data / "memory.sqlite3").is_file(), "--inprocess put its memory database in --data-dir"

    # Without --data-dir: the episode's own directory, as in processes (never the checkout's runs/memory).
    out = cli(*SHORT, "--inprocess", "--runs-dir", str(runs), "--episode-id", "rec-b")
    assert out.returncode == 0, out.stderr[-3000:]
    assert (runs / "rec-b" / "memory" / "memory.sqlite3").is_file()
    assert not (runs / "rec-b" / "recording.rrd").exists(), "no recording unless asked"

    # A data directory another store holds is refused in-process too: the directory really reaches the store.
    held = tmp_path / "held"
    store = MemoryStore(held / "memory.sqlite3")
    try:
        out = cli(*SHORT, "--inprocess", "--runs-dir", str(runs), "--data-dir", str(held))
    finally:
        store.close()
    assert out.returncode == 1 and out.stdout == ""
    errors = [ln for ln in out.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and str(held / "memory.sqlite3") in errors[0] and f"pid {os.getpid()}" in errors[0]
    assert "--data-dir" in errors[0] and "Traceback" not in out.stderr


def test_record_is_refused_as_a_directory(tmp_path: Path) -> None:
    out = cli(*SHORT, "--inprocess", "--runs-dir", str(tmp_path / "runs"), "--record", str(tmp_path), timeout=120)
    assert out.returncode != 0 and out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) <= 2 and "is a directory" in out.stderr, out.stderr


@pytest.mark.slow
def test_viewer_serves_the_episode_live_from_processes(tmp_path: Path) -> None:
    """Services as processes, real-time pacing: the viewer link is printed while the episode runs, the web viewer
    answers on it and the live gRPC stream it points at accepts connections; the recording is saved."""
    runs = tmp_path / "runs"
    args = [*SHORT[:-1], "6", "--set", "mode=realtime", "--viewer", "--runs-dir", str(runs), "--episode-id", "live"]
    proc = subprocess.Popen(
        [*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=cli_env(), cwd=REPO
    )
    lines: list[str] = []
    seen = threading.Event()

    def read() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            if line.startswith("viewer: "):
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert seen.wait(180), "".join(lines)[-3000:]
        url = next(ln for ln in lines if ln.startswith("viewer: ")).split(" ", 1)[1].strip()
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/\?url=rerun%2Bhttp%3A%2F%2F127\.0\.0\.1%3A\d+%2Fproxy", url)
        assert proc.poll() is None, "the link is printed while the episode runs"
        assert httpx.get(url, timeout=10).status_code == 200 and "re_viewer" in httpx.get(url, timeout=10).text
        grpc = urlparse(unquote(url.split("?url=", 1)[1]))
        with socket.create_connection((grpc.hostname, grpc.port), timeout=5):
            pass  # the live stream the viewer connects to
        assert proc.wait(240) == 0, "".join(lines)[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(5)
    rrd = runs / "live" / "recording.rrd"
    assert any(ln.startswith(f"recording: {rrd}") for ln in lines), "".join(lines)[-2000:]
    assert world_ticks(rrd) == list(range(120))
