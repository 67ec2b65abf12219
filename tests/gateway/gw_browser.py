"""Headless Chromium driven over the DevTools protocol on a pipe (no extra Python packages needed).

``screenshot_when(url, ready, timeout_s)`` opens ``url`` and takes screenshots until ``ready(png)`` says
the page shows what it should (a web app like the Rerun viewer needs real seconds to load and connect).
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class _Cdp:
    def __init__(self, to_browser: int, from_browser: int) -> None:
        self._w, self._r, self._buf, self._id = to_browser, from_browser, b"", 0

    def call(self, method: str, params: dict | None = None, session: str | None = None, timeout_s: float = 30):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._id:
                    if "error" in reply:
                        raise RuntimeError(f"{method}: {reply['error']}")
                    return reply["result"]
            chunk = os.read(self._r, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self._buf += chunk
        raise TimeoutError(method)


@contextmanager
def _page(
    url: str, size: tuple[int, int], extra_args: tuple[str, ...] = (), init_script: str | None = None
) -> Iterator[tuple[_Cdp, str]]:
    """Headless Chromium with one page navigated to ``url``: (DevTools connection, the page's session id).
    ``init_script`` runs in the page before any of its own scripts."""
    exe = chromium()
    if exe is None:
        raise RuntimeError("chromium is not installed (Debian: apt-get install -y chromium)")
    to_r, to_w = os.pipe()
    from_r, from_w = os.pipe()
    profile = tempfile.mkdtemp(prefix="skylane-chromium-")
    args = [
        exe, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
        "--remote-debugging-pipe", "--no-first-run", "--hide-scrollbars", f"--user-data-dir={profile}",
        f"--window-size={size[0]},{size[1]}", *extra_args, "about:blank",
    ]  # fmt: skip
    # Chromium reads DevTools commands on fd 3 and writes replies on fd 4.
    cmd = " ".join(f"'{a}'" for a in args) + f" 3<&{to_r} 4>&{from_w}"
    proc = subprocess.Popen(
        ["bash", "-c", f"exec {cmd}"],
        pass_fds=(to_r, from_w),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(to_r)
    os.close(from_w)
    try:
        cdp = _Cdp(to_w, from_r)
        target = cdp.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        sid = cdp.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        cdp.call(
            "Emulation.setDeviceMetricsOverride",
            {"width": size[0], "height": size[1], "deviceScaleFactor": 1, "mobile": False},
            sid,
        )
        if init_script:
            cdp.call("Page.enable", {}, sid)
            cdp.call("Page.addScriptToEvaluateOnNewDocument", {"source": init_script}, sid)
        cdp.call("Page.navigate", {"url": url}, sid)
        yield cdp, sid
    finally:
        proc.kill()
        proc.wait()
        os.close(to_w)
        os.close(from_r)
        shutil.rmtree(profile, ignore_errors=True)


def screenshot_when(
    url: str, ready: Callable[[bytes], bool], timeout_s: float = 90.0, size: tuple[int, int] = (1600, 900)
) -> tuple[bytes, bool]:
    """(last PNG, whether ``ready`` accepted it)."""
    with _page(url, size) as (cdp, sid):
        deadline = time.monotonic() + timeout_s
        png = b""
        while time.monotonic() < deadline:
            time.sleep(2.0)
            png = base64.b64decode(cdp.call("Page.captureScreenshot", {"format": "png"}, sid)["data"])
            if ready(png):
                return png, True
        return png, False


#: Chromium resolves no host name but 127.0.0.1: a page that needs anything from the internet (a CDN) breaks.
OFFLINE = ("--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",)


def evaluate_when(
    url: str, expression: str, timeout_s: float = 60.0, offline: bool = True, size: tuple[int, int] = (1280, 900)
) -> tuple[object, bool]:
    """Evaluate the JavaScript ``expression`` in the page every half second until it is truthy: (its last value,
    whether it became truthy). ``offline``: no host but 127.0.0.1 resolves (:data:`OFFLINE`)."""
    with _page(url, size, OFFLINE if offline else ()) as (cdp, sid):
        deadline = time.monotonic() + timeout_s
        value: object = None
        while time.monotonic() < deadline:
            time.sleep(0.5)
            res = cdp.call("Runtime.evaluate", {"expression": expression, "returnByValue": True}, sid)
            value = res.get("result", {}).get("value")
            if value:
                return value, True
        return value, False
