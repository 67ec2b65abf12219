"""The command line against real stacks: ``skylane status`` with none (defect 3), ``skylane up`` saying where
things are (defect 4), ``episode run --json`` parseable with the version stamped (defect 7), and each episode's
own data directory, a held one refused in two lines (defect 1)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from skylane.bus import Bus
from skylane.memory_store.store import MemoryStore
from skylane.runtime.version import code_version

REPO = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "skylane.cli"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def is_commit(rev: str) -> bool:
    """A commit of this checkout (the stamp is read at each process's start: others may commit meanwhile)."""
    out = subprocess.run(["git", "cat-file", "-e", f"{rev}^{{commit}}"], cwd=REPO, capture_output=True)
    return len(rev) >= 12 and out.returncode == 0


def cli_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SKYLANE_")}
    return {**env, "COLUMNS": "200", "TERM": "dumb", **extra}


def test_status_with_no_stack_answers_within_5_s() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    t0 = time.monotonic()
    assert subprocess.run([*CLI, "--version"], capture_output=True, timeout=60, env=cli_env(), cwd=REPO).returncode == 0
    startup = time.monotonic() - t0  # what every command pays before it runs (imports)
    t0 = time.monotonic()
    out = subprocess.run(
        [*CLI, "status", "--connect", endpoint], capture_output=True, text=True, timeout=60, env=cli_env(), cwd=REPO
    )
    took = time.monotonic() - t0
    assert out.returncode == 1 and out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert lines[0] == f"error: no stack at {endpoint} (nothing answered within 2 s)" and "skylane up" in lines[1]
    assert len(lines) == 2
    # status's own wait is the 2 s connect timeout (+ session teardown): within 5 s of the command's start-up
    # (measured above by --version; it depends on the plugins installed and on the machine's load)
    assert took - startup < 5.0, (took, startup)


def test_status_at_a_router_without_services_says_so(router_endpoint: str, router: Bus) -> None:
    out = subprocess.run(
        [*CLI, "status", "--connect", router_endpoint],
        capture_output=True,
        text=True,
        timeout=60,
        env=cli_env(),
        cwd=REPO,
    )
    assert out.returncode == 1
    assert f"a router answers at {router_endpoint}, but no Skylane service is live there" in out.stderr


@pytest.mark.slow
def test_up_prints_the_api_docs_viewer_and_a_working_token(tmp_path: Path) -> None:
    api, web, grpc, router = free_port(), free_port(), free_port(), f"tcp/127.0.0.1:{free_port()}"
    env = cli_env(
        SKYLANE_GATEWAY_PORT=str(api),
        SKYLANE_GATEWAY_RERUN_WEB_PORT=str(web),
        SKYLANE_GATEWAY_RERUN_GRPC_PORT=str(grpc),
        SKYLANE_GATEWAY_RUNS_DIR=str(tmp_path / "runs"),
        SKYLANE_GATEWAY_REGISTRY_PATH=str(tmp_path / "registry.sqlite3"),
    )
    args = [
        "up",
        "--router",
        router,
        "--services",
        "gateway",
        "--log-dir",
        str(tmp_path / "logs"),
        "--data-dir",
        str(tmp_path / "data"),
    ]
    up = subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
    try:
        lines: list[str] = []
        deadline = time.monotonic() + 90
        assert up.stdout is not None
        while time.monotonic() < deadline:
            line = up.stdout.readline()
            assert line, f"skylane up ended: {up.wait(5)} {up.stderr.read() if up.stderr else ''}"
            lines.append(line.rstrip())
            if "stack is up" in line:
                break
        said = {
            ln.split(":", 1)[0]: ln.split(":", 1)[1].strip()
            for ln in lines
            if ln.split(":", 1)[0] in ("API", "docs", "viewer", "token")
        }
        url = f"http://127.0.0.1:{api}"
        assert said["API"].startswith(f"{url} "), lines
        assert said["docs"].startswith(f"{url}/docs "), lines
        assert said["viewer"].startswith(f"http://127.0.0.1:{web} "), lines
        token = said["token"].split()[0]
        assert "generated for this stack" in said["token"] and len(token) >= 16
        assert f"data: {tmp_path / 'data'}/" in "\n".join(lines)
        # The printed token is the gateway's: a write with it passes authentication (and fails validation).
        assert httpx.post(f"{url}/episodes", json={}, headers={"Authorization": f"Bearer {token}"}).status_code == 422
        assert (
            httpx.post(f"{url}/episodes", json={}, headers={"Authorization": "Bearer " + "x" * 32}).status_code == 401
        )
        assert httpx.get(f"{url}/docs").status_code == 200
        # status finds the stack, with the one version label
        st = subprocess.run(
            [*CLI, "status", "--connect", router, "--json"],
            capture_output=True,
            text=True,
            timeout=60,
            env=cli_env(),
            cwd=REPO,
        )
        assert st.returncode == 0, st.stderr
        (gw,) = json.loads(st.stdout)
        assert gw["service"] == "gateway" and gw["version"].startswith(f"{code_version().version}+")
        assert gw["alive"] is True, "its liveliness token is up (compose's healthchecks read this)"
        assert is_commit(gw["version"].split("+")[1][:12])
        assert gw["detail"]["viewer_url"] == f"http://127.0.0.1:{web}"
    finally:
        up.send_signal(signal.SIGINT)
        assert up.wait(30) == 0


@pytest.mark.slow
def test_episode_json_parses_carries_the_version_and_gets_its_own_data_dir(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    args = [
        "episode",
        "run",
        "default",
        "--n-uavs",
        "2",
        "--duration-s",
        "1",
        "--set",
        "seed=3",
        "--set",
        "agents.memory_k=4",
        "--json",
        "--runs-dir",
        str(runs),
        "--episode-id",
        "cli-json",
    ]
    out = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=240, env=cli_env(), cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:]
    metrics = json.loads(out.stdout)  # stdout is the JSON alone; the progress went to stderr
    assert "ticks" in out.stderr and metrics["ticks"] == 20 and metrics["seed"] == 3
    stamp = metrics["code_version"]
    assert stamp["version"] == code_version().version and is_commit(stamp["commit"])
    on_disk = json.loads((runs / "cli-json" / "metrics.json").read_text())
    assert on_disk["code_version"] == stamp
    scenario = json.loads((runs / "cli-json" / "scenario.json").read_text())
    assert scenario["seed"] == 3 and scenario["agents"]["memory_k"] == 4 and scenario["n_uavs"] == 2
    assert (runs / "cli-json" / "memory" / "memory.sqlite3").is_file()  # its own, not runs/memory

    # A data directory another stack holds (here: a store open in this process) is refused at start.
    held = tmp_path / "shared"
    store = MemoryStore(held / "memory.sqlite3")
    try:
        args = [
            "episode",
            "run",
            "default",
            "--n-uavs",
            "2",
            "--duration-s",
            "1",
            "--runs-dir",
            str(runs),
            "--data-dir",
            str(held),
        ]
        out = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=240, env=cli_env(), cwd=REPO)
    finally:
        store.close()
    assert out.returncode == 1 and out.stdout == ""
    err = [ln for ln in out.stderr.strip().splitlines() if ln.startswith(("error:", "  log:"))]
    assert len(err) == 2, out.stderr
    assert err[0].startswith("error: memory-store-0 exited with code 1 at start: memory database ")
    assert f"{held / 'memory.sqlite3'} is in use by another memory-store (pid {os.getpid()} " in err[0]
    assert "--data-dir" in err[0]
