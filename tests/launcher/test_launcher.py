"""The launcher end to end: six services as separate processes, health over the bus, kill -9 seen through
liveliness, and no process left behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import psutil
import pytest

from skylane.launcher import SERVICES, Launcher, RestartPolicy
from skylane.schemas import keys


@pytest.fixture
def stack(router_endpoint: str, tmp_path):
    launcher = Launcher(router_endpoint=router_endpoint, log_dir=tmp_path / "logs")
    launcher.start(ready_timeout_s=90)
    try:
        yield launcher
    finally:
        launcher.stop()


def test_six_services_up_as_processes_answer_health(stack: Launcher) -> None:
    reports = stack.health()
    assert sorted(r.service for r in reports) == sorted(SERVICES)
    pids = {r.pid for r in reports}
    assert len(pids) == 6 and os.getpid() not in pids  # six distinct OS processes
    assert {c.proc.pid for c in stack.children} == pids
    for r in reports:
        assert r.status.value == "ok" and r.uptime_s > 0 and r.version


def test_kill_9_is_seen_through_liveliness_in_under_a_second(stack: Launcher) -> None:
    victim = next(c for c in stack.children if c.service == "channel")
    key = keys.alive(victim.service, victim.instance)
    left = threading.Event()
    stack.bus.watch_liveliness(keys.alive_all(), on_leave=lambda k: k == key and left.set(), history=False)
    t0 = time.monotonic()
    os.kill(victim.proc.pid, signal.SIGKILL)
    assert left.wait(1.0)
    assert time.monotonic() - t0 < 1.0
    assert sorted(r.service for r in stack.health()) == sorted(set(SERVICES) - {"channel"})


def test_shutdown_leaves_no_process_behind(router_endpoint: str, tmp_path) -> None:
    launcher = Launcher(router_endpoint=router_endpoint, log_dir=tmp_path / "logs")
    launcher.start(ready_timeout_s=90)
    pids = [c.proc.pid for c in launcher.children]
    launcher.stop()
    time.sleep(0.2)
    assert not [p for p in pids if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]


def test_skylane_up_stops_everything_on_sigterm(router_endpoint: str, tmp_path) -> None:
    """The CLI as a user runs it: `skylane up`, then SIGTERM; then the launcher itself is kill -9'd."""
    cmd = [sys.executable, "-m", "skylane.cli", "up", "--router", router_endpoint, "--log-dir", str(tmp_path)]
    for how in (signal.SIGTERM, signal.SIGKILL):
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        out = ""
        deadline = time.monotonic() + 90
        while "stack is up" not in out:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, f"skylane up exited early:\n{out}"
            out += line
            assert time.monotonic() < deadline, out
        children = psutil.Process(proc.pid).children(recursive=True)
        assert len(children) == 6
        proc.send_signal(how)
        proc.wait(timeout=10)
        # after SIGKILL of the launcher the services notice their parent is gone and stop by themselves
        _gone, alive = psutil.wait_procs(children, timeout=8)
        assert not alive, f"orphans after {how.name}: {[p.pid for p in alive]}"


def test_a_supervised_stack_restarts_a_dead_service_and_keeps_the_others(
    router_endpoint: str, tmp_path, caplog
) -> None:
    """Under supervision (what `skylane up` runs) a kill -9 of one service is logged and the service comes back
    after its backoff; the other services keep their processes."""
    launcher = Launcher(
        services=("channel", "haps-meta"),
        router_endpoint=router_endpoint,
        log_dir=tmp_path / "logs",
        restart=RestartPolicy(initial_s=0.5),
    )
    launcher.start(ready_timeout_s=90)
    try:
        launcher.start_supervisor(period_s=0.1)
        channel = next(c for c in launcher.children if c.service == "channel")
        victim = next(c for c in launcher.children if c.service == "haps-meta")
        key = keys.alive("haps-meta", victim.instance)
        back = threading.Event()
        launcher.bus.watch_liveliness(keys.alive_all(), on_join=lambda k: k == key and back.set(), history=False)
        with caplog.at_level("WARNING", logger="skylane.launcher"):
            t0 = time.monotonic()
            os.kill(victim.proc.pid, signal.SIGKILL)
            assert back.wait(60), "haps-meta never came back"
            back_s = time.monotonic() - t0
        now = next(c for c in launcher.children if c.service == "haps-meta")
        assert now.proc.pid != victim.proc.pid and now.restarts == 1 and now.proc.poll() is None
        assert channel.proc.poll() is None and channel in launcher.children  # untouched
        assert sorted(r.service for r in launcher.health()) == ["channel", "haps-meta"]
        messages = [r.getMessage() for r in caplog.records]
        assert "service exited; restarting it" in messages and "service restarted" in messages
        print(f"haps-meta kill -9 -> live again after {back_s:.2f} s")
    finally:
        launcher.stop()
    assert (
        RestartPolicy().delay_s(0) == 1.0 and RestartPolicy().delay_s(3) == 8.0 and RestartPolicy().delay_s(9) == 30.0
    )
