"""Leak check (issue 18, item 8): threads and RSS of the gateway and the sim over many episodes.

The episode services and the gateway run as their own processes (the launcher); episodes are launched one
after the other through the gateway's REST API (each recorded to Rerun, as by default). After each episode
once the gateway has released the episode (its recorder closed), the gateway's and the sim's thread counts
and resident memory are read from /proc: RSS, its shared part (``RssShmem``) and the Zenoh shared-memory pools
the process maps (16 MiB segments in /dev/shm: its own, and those of the sessions that send it messages of
3 KiB or more). The baseline is the value after ``--warmup``
episodes (default 1, the bar of issue 18); the bar: threads no more than after the warm-up, RSS within 10 %.

``.venv/bin/python bench/leaks.py --episodes 50`` prints one JSON object (progress on stderr);
tests/fault/test_leaks.py runs a short version.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import tempfile
import time
from pathlib import Path

import httpx
import psutil

from skylane.launcher import SERVICES, Launcher

TOKEN = "l" * 32


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _shm_pools(pid: int) -> int:
    """How many Zenoh shared-memory pools (``/dev/shm/<n>.zenoh`` mappings of 8 MiB or more) the process maps."""
    maps = psutil.Process(pid).memory_maps(grouped=False)
    return len({m.path for m in maps if m.path.endswith(".zenoh") and m.size >= 8 << 20})


def _sample(pid: int) -> dict:
    p = psutil.Process(pid)
    status = dict(ln.split(":", 1) for ln in Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in ln)
    shmem_kb = int(status.get("RssShmem", "0 kB").split()[0])
    return {
        "threads": p.num_threads(),
        "rss_mb": round(p.memory_info().rss / 2**20, 1),
        "rss_shmem_mb": round(shmem_kb / 2**10, 1),
        "shm_pools": _shm_pools(pid),
    }


def _released(client: httpx.Client, timeout_s: float = 30.0) -> float:
    """Seconds until the gateway holds no episode (its recorders closed), polled on GET /health."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if not client.get("/health").json()["gateway"]["detail"].get("live_episodes"):
            break
        time.sleep(0.1)
    return time.monotonic() - t0


def run(
    episodes: int, workdir: Path, duration_s: float = 2.0, n_uavs: int = 4, warmup: int = 1, progress: bool = True
) -> dict:
    port = _port()
    launcher = Launcher(
        services=SERVICES,
        router_endpoint=f"tcp/127.0.0.1:{_port()}",
        log_dir=workdir / "logs",
        data_dir=workdir / "data",
        runs_dir=workdir / "runs",
        env={
            "SKYLANE_GATEWAY_REGISTRY_PATH": str(workdir / "registry.sqlite3"),
            "SKYLANE_GATEWAY_PORT": str(port),
            "SKYLANE_GATEWAY_AUTH_TOKEN": TOKEN,
            "SKYLANE_GATEWAY_RERUN_GRPC_PORT": str(_port()),
            "SKYLANE_GATEWAY_RERUN_WEB_PORT": str(_port()),
            "SKYLANE_LOG_LEVEL": "WARNING",
        },
    )
    rows = []
    with launcher, httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as client:
        pids = {c.service: c.proc.pid for c in launcher.children}
        overrides = {"n_uavs": n_uavs, "duration_s": duration_s}
        t0 = time.monotonic()
        for i in range(episodes):
            ep = f"leak-{i}"
            r = client.post(
                "/episodes",
                json={"scenario": "default", "overrides": overrides, "episode_id": ep},
                headers={"Authorization": f"Bearer {TOKEN}"},
            )
            r.raise_for_status()
            while client.get(f"/episodes/{ep}").json()["state"] in ("queued", "running"):
                time.sleep(0.1)
            state = client.get(f"/episodes/{ep}").json()["state"]
            released_s = _released(client)  # the recorder closes after the final status
            time.sleep(0.5)  # the sim's episode worker trims its arena after the final status
            row = {"episode": i, "state": state, "released_s": round(released_s, 2)}
            row.update({svc: _sample(pids[svc]) for svc in ("gateway", "sim")})
            rows.append(row)
            if progress:
                print(json.dumps(row), f"{time.monotonic() - t0:.0f} s", file=sys.stderr)
    first, base, last = rows[0], rows[warmup - 1], rows[-1]
    out = {"episodes": episodes, "warmup": warmup, "duration_s": duration_s, "n_uavs": n_uavs, "rows": rows}
    out["growth"] = {}
    for svc in ("gateway", "sim"):
        out["growth"][svc] = {
            "rss_mb_after_first": first[svc]["rss_mb"],
            "threads_after_first": first[svc]["threads"],
            "threads_after_warmup": base[svc]["threads"],
            "threads_last": last[svc]["threads"],
            "threads_max": max(r[svc]["threads"] for r in rows),
            "rss_mb_after_warmup": base[svc]["rss_mb"],
            "rss_shmem_mb_after_warmup": base[svc]["rss_shmem_mb"],
            "rss_shmem_mb_last": last[svc]["rss_shmem_mb"],
            "shm_pools_after_warmup": base[svc]["shm_pools"],
            "shm_pools_last": last[svc]["shm_pools"],
            "rss_mb_last": last[svc]["rss_mb"],
            "rss_growth_pct": round(100.0 * (last[svc]["rss_mb"] / base[svc]["rss_mb"] - 1.0), 1),
            # what the process itself holds (RSS less the shared-memory segments it maps)
            "rss_private_growth_pct": round(
                100.0
                * (
                    (last[svc]["rss_mb"] - last[svc]["rss_shmem_mb"])
                    / (base[svc]["rss_mb"] - base[svc]["rss_shmem_mb"])
                    - 1.0
                ),
                1,
            ),
            "rss_mb_per_episode": round((last[svc]["rss_mb"] - base[svc]["rss_mb"]) / max(episodes - warmup, 1), 3),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--duration-s", type=float, default=2.0)
    ap.add_argument("--warmup", type=int, default=1, help="Episodes before the baseline is taken.")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        report = run(args.episodes, Path(d), args.duration_s, warmup=args.warmup)
    report["rows"] = report["rows"][:: max(1, len(report["rows"]) // 10)] + report["rows"][-1:]
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
