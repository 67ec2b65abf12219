"""The sweep end to end: the CLI on the smoke experiment, resume after kill -9, order independence (two
orders, one worker vs two), the local process pool vs a local 2-worker Ray cluster, and the defined memory
state. Per-episode metrics are compared without their wall-clock fields."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from skylane.lab import experiments as xp
from skylane.lab import methods as mth
from skylane.lab.memory_state import load_snapshot, snapshot_path
from skylane.lab.records import EPISODES_FILE, read_records
from skylane.lab.sweep import SweepError, run_sweep
from skylane.runtime.version import code_version

#: metrics.json fields measured on the wall clock: they differ between any two runs.
WALL = {"wall_time_s", "real_time_factor", "setup_s", "latency_s"}
N = 20  # episodes of smoke: 5 methods × 2 densities × 2 seeds
ENV = {"SKYLANE_GIT_COMMIT": "0123456789ab" * 3 + "0123", "SKYLANE_GIT_DIRTY": "0"}


@pytest.fixture(scope="module", autouse=True)
def fixed_code_version():
    """One code version for this module and its worker processes, whatever others commit meanwhile."""
    old = {k: os.environ.get(k) for k in ENV}
    os.environ.update(ENV)
    code_version.cache_clear()
    yield
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    code_version.cache_clear()


def per_episode(results: Path) -> dict[tuple, dict]:
    out = {}
    for r in read_records(results):
        assert r.status == "ok", r.error
        k = (r.key.method, r.key.n_uavs, r.key.seed, r.key.scenario_hash)
        assert k not in out, f"episode {k} recorded twice"
        out[k] = {m: v for m, v in r.metrics.items() if m not in WALL} | {"memory": r.memory}
    return out


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> Path:
    """The smoke experiment through `skylane lab sweep` (two pool workers)."""
    from skylane.cli import app

    out = tmp_path_factory.mktemp("sweep") / "smoke"
    r = CliRunner().invoke(app, ["lab", "sweep", "smoke", "--results", str(out), "--workers", "2", "--quiet"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    assert summary["ok"] == summary["total"] == N and summary["skipped"] == 0
    return out


def test_smoke_end_to_end(baseline: Path) -> None:
    eps = per_episode(baseline)
    exp = xp.load("smoke")
    assert len(eps) == N
    fresh = {m.name for m in map(mth.get, exp.methods) if m.memory is mth.MemoryMode.fresh}
    assert {(k[0], k[1]) for k in eps} == {(m, n) for m in exp.methods for n in exp.densities}
    for r in read_records(baseline):
        d = baseline / r.artifacts
        assert (d / "metrics.json").is_file() and (d / "ticks.csv").is_file()
        assert d == baseline / "episodes" / r.key.method / f"M{r.key.n_uavs}" / f"seed{r.key.seed}"
        assert r.metrics["ticks"] == 40 and r.key.code == code_version().label
    # warm methods start from the density's snapshot, built from warm-up seeds
    for n in exp.densities:
        snap = load_snapshot(snapshot_path(baseline, n))
        assert snap.meta["seeds"] == [xp.warmup_seed(n, 0)] and sum(map(len, snap.pools.values())) > 0
        assert {e["memory"] for k, e in eps.items() if k[1] == n and k[0] not in fresh} == {snap.label}
    # methods with fresh pools (the learned baselines) start from empty memory
    assert {k[0] for k, e in eps.items() if e["memory"] == "fresh"} == fresh


def test_rerun_skips_finished_episodes(baseline: Path) -> None:
    before = (baseline / EPISODES_FILE).read_bytes()
    res = run_sweep(xp.load("smoke"), results=baseline, workers=1, progress=False)
    assert (res.ran, res.skipped) == (0, N)
    assert (baseline / EPISODES_FILE).read_bytes() == before


def test_order_worker_count_and_mixed_versions(baseline: Path, tmp_path: Path) -> None:
    """Reversed order on one worker (the baseline ran in order on two) gives the same episodes. The folder
    starts with 3 of the baseline's records stamped with another code version: refused by default, skipped
    with --allow-mixed-versions."""
    out = tmp_path / "reversed"
    out.mkdir()
    other = [json.loads(x) for x in (baseline / EPISODES_FILE).read_text().splitlines()[:3]]
    for d in other:
        d["key"]["code"] = "0.0.9+feedfacecafe"
    (out / EPISODES_FILE).write_text("".join(json.dumps(d) + "\n" for d in other))
    with pytest.raises(SweepError, match=r"holds episodes of code 0.0.9\+feedfacecafe; .*--allow-mixed-versions"):
        run_sweep(xp.load("smoke"), results=out, progress=False)
    res = run_sweep(
        xp.load("smoke"), results=out, workers=1, order=lambda ts: ts[::-1], allow_mixed_versions=True, progress=False
    )
    assert (res.skipped, res.ok) == (3, N - 3)
    assert per_episode(out) == per_episode(baseline)


def test_resume_after_kill_9_equals_an_uninterrupted_run(baseline: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "skylane.cli", "lab", "sweep", "smoke", "--results", str(out), "--workers", "1"]
    env = {**os.environ, **ENV}
    p = subprocess.Popen(
        [*cmd, "--quiet"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    log = out / EPISODES_FILE
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and p.poll() is None:
            if log.exists() and log.read_bytes().count(b"\n") >= 1:
                break
            time.sleep(0.005)
        os.killpg(p.pid, signal.SIGKILL)  # the sweep and its worker processes, at once
    finally:
        p.wait(10)
    n_before = len(list(read_records(out)))
    assert 1 <= n_before < N, f"the kill came too late ({n_before} records)"
    with open(log, "ab") as fh:  # a line the kill cut short: never acknowledged, must not break the resume
        fh.write(b'{"experiment": "smoke", "key": {"meth')
    r = subprocess.run([*cmd, "--quiet"], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout)["skipped"] == n_before
    assert per_episode(out) == per_episode(baseline)


def test_ray_equals_the_pool(baseline: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    # a warm and a fresh method at one density (a Ray cluster's start is what costs here)
    exp = xp.load("smoke").select(["proposed", "ddqn-joint"]).model_copy(update={"densities": [3]})
    res = run_sweep(exp, results=out, workers=2, ray=True, progress=False)
    assert res.ok == 4
    base = {k: v for k, v in per_episode(baseline).items() if k[0] in exp.methods and k[1] == 3}
    assert per_episode(out) == base


def test_a_failing_episode_is_recorded_retried_once_and_does_not_stop_the_sweep(tmp_path: Path) -> None:
    # a real failure: the agent host refuses an externally driven tele selector without an RL environment
    p = tmp_path / "fails.yaml"
    p.write_text(
        "name: fails\nbase_scenario: paper-m5\nmethods: [proposed]\ndensities: [2]\nepisodes: 2\nduration_s: 1\n"
        "warmup: {episodes: 0}\noverrides: {agents: {tele_selector: external}}\n"
    )
    out = tmp_path / "out"
    res = run_sweep(xp.load(p), results=out, workers=1, progress=False)
    assert (res.ok, res.failed_attempts, res.failed_episodes) == (0, 4, 2)
    recs = list(read_records(out))
    assert sorted((r.key.seed, r.attempt) for r in recs) == [(20000, 1), (20000, 2), (20001, 1), (20001, 2)]
    assert all(r.status == "failed" and "RL environment" in (r.error or "") for r in recs)
    assert all(r.memory == "fresh" for r in recs)  # warm-up of 0 episodes: empty pools
    assert run_sweep(xp.load(p), results=out, workers=1, progress=False).skipped == 2  # the retry was spent
