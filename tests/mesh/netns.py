"""Two network namespaces joined by a veth pair: two "hosts" on this machine for the meshed-router tests.

The test makes both namespaces and the link itself and removes them afterwards, whatever happened: each
namespace has its own loopback and one end of the veth pair, addresses from 10.254.<k>.0/30 and no other
route, so traffic cannot leave them (no default route, no interface into this machine's namespace) and the
only addresses ever dialled are the two ends of the link and each namespace's own 127.0.0.1.

``Sites.available()`` says why the tests cannot run here (not root, no ``ip``, namespaces refused); processes
run in a namespace with :meth:`Sites.spawn` (``ip netns exec``), and Python code of this process with
:meth:`Sites.call` (a thread joined to the namespace with setns(2), so e.g. an HTTP client reaches the
gateway inside). :meth:`Sites.cut` and :meth:`Sites.restore` take the link down and up.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CLONE_NEWNET = 0x40000000
PREFIX = "skyl"  # every namespace and interface these tests make starts with it


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=20)


def unavailable_reason() -> str | None:
    """Why two namespaces cannot be made here, or None."""
    if os.name != "posix" or not hasattr(os, "geteuid"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (run the tests as root, as CI does)"
    if shutil.which("ip") is None:
        return "iproute2 is missing: apt-get install -y iproute2 (scripts/ci-system-deps.sh does it as root)"
    probe = f"{PREFIX}-probe-{os.getpid()}"
    r = _ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"this machine refuses network namespaces (`ip netns add`: {r.stderr.strip()})"
    _ip("netns", "del", probe, check=False)
    return None


def _sweep_stale() -> None:
    """Namespaces of an earlier run that was killed before its cleanup (its pid is gone)."""
    r = _ip("netns", "list", check=False)
    for line in r.stdout.splitlines():
        name = line.split()[0] if line.strip() else ""
        parts = name.split("-")
        if len(parts) == 3 and parts[0] == PREFIX and parts[1].isdigit() and not Path(f"/proc/{parts[1]}").exists():
            _ip("netns", "del", name, check=False)


@dataclass
class Sites:
    """Namespaces ``central`` and ``edge`` (names ``skyl-<pid>-c`` / ``-e``) and the veth pair between them.

    ``central_ip`` / ``edge_ip`` are the link's two ends. Use as a context manager: leaving it stops every
    process started with :meth:`spawn` and deletes both namespaces (and with them the link)."""

    log_dir: Path
    subnet: int = 0  # the third octet: 10.254.<subnet>.0/30
    procs: list[tuple[str, subprocess.Popen]] = field(default_factory=list)
    _executors: dict[str, ThreadPoolExecutor] = field(default_factory=dict)

    def __post_init__(self) -> None:
        tag = str(os.getpid())
        self.ns = {"central": f"{PREFIX}-{tag}-c", "edge": f"{PREFIX}-{tag}-e"}
        self.veth = {"central": f"{PREFIX}{tag}c"[:15], "edge": f"{PREFIX}{tag}e"[:15]}
        self.central_ip, self.edge_ip = f"10.254.{self.subnet}.1", f"10.254.{self.subnet}.2"

    # --- lifecycle ------------------------------------------------------------------------------
    def __enter__(self) -> Sites:
        _sweep_stale()
        self.log_dir.mkdir(parents=True, exist_ok=True)
        try:
            for ns in self.ns.values():
                _ip("netns", "add", ns)
                _ip("-n", ns, "link", "set", "lo", "up")
            c, e = self.ns["central"], self.ns["edge"]
            vc, ve = self.veth["central"], self.veth["edge"]
            # both ends are made inside the namespaces: no interface ever appears in this machine's namespace
            _ip("link", "add", vc, "netns", c, "type", "veth", "peer", "name", ve, "netns", e)
            _ip("-n", c, "addr", "add", f"{self.central_ip}/30", "dev", vc)
            _ip("-n", e, "addr", "add", f"{self.edge_ip}/30", "dev", ve)
            self.restore()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop every process (SIGTERM, then SIGKILL after 5 s), then delete both namespaces."""
        for ex in self._executors.values():
            ex.shutdown(wait=False, cancel_futures=True)
        self._executors.clear()
        for _, p in self.procs:
            if p.poll() is None:
                try:
                    os.kill(p.pid, signal.SIGCONT)  # a stopped process cannot act on SIGTERM
                except ProcessLookupError:
                    pass
                p.terminate()
        deadline = time.monotonic() + 5.0
        for _, p in self.procs:
            try:
                p.wait(max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        self.procs.clear()
        for ns in self.ns.values():
            _ip("netns", "del", ns, check=False)

    # --- the link -------------------------------------------------------------------------------
    def cut(self) -> None:
        """Take both ends of the link down: what a cable pulled or a radio lost does to the routers."""
        for site in ("central", "edge"):
            _ip("-n", self.ns[site], "link", "set", self.veth[site], "down")

    def restore(self) -> None:
        for site in ("central", "edge"):
            _ip("-n", self.ns[site], "link", "set", self.veth[site], "up")

    def routes(self, site: str) -> list[str]:
        return [ln for ln in _ip("-n", self.ns[site], "route", "show").stdout.splitlines() if ln.strip()]

    def interfaces(self, site: str) -> list[str]:
        out = _ip("-n", self.ns[site], "-o", "link", "show").stdout
        return [ln.split(":")[1].strip().split("@")[0] for ln in out.splitlines() if ln.strip()]

    # --- running things inside ------------------------------------------------------------------
    def spawn(self, site: str, name: str, argv: list[str], env: dict[str, str]) -> subprocess.Popen:
        """``argv`` in ``site``'s namespace, its output in ``log_dir/<name>.log``; stopped by :meth:`close`."""
        log = open(self.log_dir / f"{name}.log", "ab")  # noqa: SIM115 - the child owns it
        try:
            p = subprocess.Popen(
                ["ip", "netns", "exec", self.ns[site], *argv],
                env={**os.environ, **env, "PYTHONUNBUFFERED": "1"},
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        finally:
            log.close()
        self.procs.append((name, p))
        return p

    def stop(self, name: str) -> None:
        """Stop the process started as ``name`` (SIGTERM, SIGKILL after 5 s) and forget it."""
        for entry in [e for e in self.procs if e[0] == name]:
            p = entry[1]
            p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
            self.procs.remove(entry)

    def log_tail(self, name: str, chars: int = 1500) -> str:
        path = self.log_dir / f"{name}.log"
        return path.read_text(errors="replace")[-chars:] if path.is_file() else "(no log)"

    def call(self, site: str, fn: Callable[..., Any], *args: Any, timeout_s: float = 30.0) -> Any:
        """Run ``fn(*args)`` on a thread of this process that lives in ``site``'s namespace."""
        ex = self._executors.get(site)
        if ex is None:
            ex = ThreadPoolExecutor(1, f"netns-{site}", initializer=_enter, initargs=(self.ns[site],))
            self._executors[site] = ex
        return ex.submit(fn, *args).result(timeout_s)


_libc = ctypes.CDLL(None, use_errno=True)


def _enter(ns: str) -> None:
    """Join this thread (only this one) to network namespace ``ns``."""
    fd = os.open(f"/run/netns/{ns}", os.O_RDONLY)
    try:
        if _libc.setns(fd, CLONE_NEWNET) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"setns into {ns}: {os.strerror(err)}")
    finally:
        os.close(fd)
    threading.current_thread().name = f"netns-{ns}"
