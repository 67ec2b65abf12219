"""The live web viewer, opened from the link the API returns, in a real headless Chromium.

Set SKYLANE_UPDATE_SCREENSHOT=1 to refresh docs/viewer-screenshot.png from this test.
"""

from __future__ import annotations

import io
import os
import shutil
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from gw_browser import chromium, evaluate_when
from gw_helpers import free_port
from gw_viewer import TIME_TYPE_DURATION_NS, active_recording, inspect_viewer, timeline
from PIL import Image
from test_service_process import TOKEN, spawn_gateway, stop, wait_live

DOCS_SHOT = Path(__file__).resolve().parents[2] / "docs" / "viewer-screenshot.png"


def shows_scene(png: bytes) -> bool:
    """The 3D view (left part, below the top bar) holds the orange HAPS and at least two BS colours."""
    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    view = a[80:, 20 : a.shape[1] * 55 // 100]

    def near(rgb: tuple[int, int, int], tol: int = 30) -> int:
        return int((np.abs(view - np.array(rgb)).max(axis=-1) < tol).sum())

    bs_colours = [(31, 119, 180), (44, 160, 44), (148, 103, 189), (23, 190, 207)]
    return near((255, 127, 14)) > 40 and sum(near(c) > 20 for c in bs_colours) >= 2


#: The unit of each panel group: the first segment of a plotted entity's path (skylane.gateway.recorder).
UNITS = {
    "mbit_s": "Mbit/s",
    "db": "dB",
    "uavs": "UAVs",
    "deg": "deg",
    "deg_s": "deg/s",
    "count": "count",
    "percent": "%",
    "reward": "dimensionless",
}


def on_screen(state: dict, _bp: dict, png: bytes) -> bool:
    rec = active_recording(state)
    return rec is not None and timeline(rec, "sim_time") is not None and shows_scene(png)


def glance_problems(state: dict, bp: dict) -> list[str]:
    """What keeps the viewer from reading at a glance (issue 17, defect 8), as the viewer itself reports it:
    the time axis is not sim seconds, a time-series panel mixes units or does not name its unit, a legend is
    shown (it covers the plot and cannot list every UAV of a fleet: the colour key names the colours)."""
    out: list[str] = []
    rec = active_recording(state)
    cursor = (rec or {}).get("current_time", {})
    if cursor.get("timeline", {}).get("name") != "sim_time" or cursor.get("time_type") != TIME_TYPE_DURATION_NS:
        out.append(f"time axis is {cursor.get('timeline')}, not sim_time in seconds")
    series = [v for v in state.get("views", []) if v.get("class") == "TimeSeries"]
    if len(series) < 6:
        out.append(f"only {len(series)} time-series panels")
    for v in series:
        unit = UNITS.get(v["origin"].strip("/").split("/")[0])
        if unit is None or not v["name"].endswith(f"({unit})"):
            out.append(f"panel {v['name']!r} on {v['origin']} is not one unit group")
    for key, entry in bp.items():
        if entry.get("ViewBlueprint", {}).get("class_identifier") == "TimeSeries":
            legend = bp.get(f"{key}/PlotLegend", {}).get("PlotLegend", {})
            if legend.get("visible") is not False:
                out.append(f"panel {entry['ViewBlueprint'].get('display_name')!r} shows a legend")
    if not any(e.get("ViewBlueprint", {}).get("class_identifier") == "TextDocument" for e in bp.values()):
        out.append("no colour key")
    return out


#: What Swagger UI draws once its JS ran and it rendered the gateway's OpenAPI document: the title and the
#: operations (none of it is in the HTML the server sends).
SWAGGER_RENDERED = """(() => {
  const title = document.querySelector('.swagger-ui .info .title');
  const ops = document.querySelectorAll('.swagger-ui .opblock').length;
  return title && title.textContent.includes('Skylane gateway') && ops >= 5 ? `${title.textContent} / ${ops}` : '';
})()"""


def test_docs_render_offline(router_endpoint, client_bus, tmp_path):
    """/docs in a browser that can resolve no host but 127.0.0.1 (issue 17, defect 6): Swagger UI comes from the
    gateway (fastapi-offline's assets), not a CDN, and renders every operation."""
    if chromium() is None:
        pytest.fail("chromium is needed for this test: apt-get install -y chromium (scripts/ci-system-deps.sh)")
    port = free_port()
    proc = spawn_gateway(router_endpoint, tmp_path, port)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_live(client_bus, "gw-test", proc, tmp_path)
        html = httpx.get(f"{url}/docs").text
        assert "/docs-static/swagger-ui-bundle.js" in html and "cdn." not in html
        assert httpx.get(f"{url}/docs-static/swagger-ui-bundle.js").status_code == 200
        value, ok = evaluate_when(f"{url}/docs", SWAGGER_RENDERED, timeout_s=60, offline=True)
        assert ok, f"Swagger UI did not render offline (last: {value!r})"
    finally:
        if proc.poll() is None:
            stop(proc)


@pytest.mark.slow
def test_live_viewer_shows_the_episode(router_endpoint, client_bus, sim, tmp_path):
    if chromium() is None:
        pytest.fail("chromium is needed for this test: apt-get install -y chromium (scripts/ci-system-deps.sh)")
    sim.tick_wall_s = 0.05
    port, web, grpc = free_port(), free_port(), free_port()
    proc = spawn_gateway(router_endpoint, tmp_path, port, web_port=web, grpc_port=grpc)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_live(client_bus, "gw-test", proc, tmp_path)
        r = httpx.post(
            f"{url}/episodes",
            json={"scenario": "default", "overrides": {"n_uavs": 8, "duration_s": 60}, "episode_id": "view"},
            headers={"Authorization": f"Bearer {TOKEN}"},
            timeout=10,
        )
        assert r.status_code == 201, r.text
        time.sleep(2.0)  # a few dozen ticks, past the first association changes
        link = httpx.get(f"{url}/episodes/view/viewer").json()
        assert link["live"] and link["source_url"] == f"rerun+http://127.0.0.1:{grpc}/proxy"
        assert link["viewer_url"].startswith(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp")
        state, bp, png, ok = inspect_viewer(link["viewer_url"], on_screen, timeout_s=150)
        (tmp_path / "viewer.png").write_bytes(png)
        assert ok, f"the viewer never showed the scene; last screenshot: {tmp_path / 'viewer.png'}, state {state}"
        assert not glance_problems(state, bp), glance_problems(state, bp)
        assert httpx.post(f"{url}/episodes/view/stop", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
        deadline = time.monotonic() + 20
        while (link := httpx.get(f"{url}/episodes/view/viewer").json())["live"]:
            assert time.monotonic() < deadline, link
            time.sleep(0.2)
        # Finished: the viewer loads the saved .rrd from the API (cross-origin, allowed by the gateway's CORS).
        assert link["source_url"] == f"{url}/episodes/view/recording.rrd"
        last_tick = httpx.get(f"{url}/episodes/view").json()["tick"]

        def loaded(state: dict, bp: dict, png: bytes) -> bool:
            return on_screen(state, bp, png) and not state.get("loading")

        state, bp, png, ok = inspect_viewer(link["viewer_url"], loaded, timeout_s=150)
        (tmp_path / "viewer-finished.png").write_bytes(png)
        assert ok, f"the viewer never loaded the saved recording; last screenshot: {tmp_path / 'viewer-finished.png'}"
        assert not glance_problems(state, bp), glance_problems(state, bp)
        # A finished recording opens at its last tick: the cursor sits at the end of the sim-time range, the
        # episode's last tick (tick k at k · 50 ms).
        sim_time = timeline(active_recording(state), "sim_time")
        end_ns = sim_time["time_range"]["end"]
        assert end_ns >= (last_tick - 1) * 50_000_000 and last_tick > 20, (last_tick, sim_time)
        assert sim_time.get("current_time", {}).get("time") == end_ns, sim_time
    finally:
        if proc.poll() is None:
            stop(proc)


@pytest.mark.slow
def test_live_viewer_on_the_real_stack(tmp_path):
    """The same through the launcher's real services (PyBullet, 3GPP channel, agents): the docs screenshot."""
    if chromium() is None:
        pytest.fail("chromium is needed for this test: apt-get install -y chromium (scripts/ci-system-deps.sh)")
    from skylane.launcher import Launcher

    port, web, grpc = free_port(), free_port(), free_port()
    env = {
        "SKYLANE_GATEWAY_PORT": str(port),
        "SKYLANE_GATEWAY_AUTH_TOKEN": TOKEN,
        "SKYLANE_GATEWAY_RUNS_DIR": str(tmp_path / "runs"),
        "SKYLANE_GATEWAY_REGISTRY_PATH": str(tmp_path / "registry.sqlite3"),
        "SKYLANE_GATEWAY_RERUN_GRPC_PORT": str(grpc),
        "SKYLANE_GATEWAY_RERUN_WEB_PORT": str(web),
        "SKYLANE_GATEWAY_SIM_TIMEOUT_S": "10",
    }
    url = f"http://127.0.0.1:{port}"
    auth = {"Authorization": f"Bearer {TOKEN}"}
    with Launcher(router_endpoint=f"tcp/127.0.0.1:{free_port()}", log_dir=tmp_path / "logs", env=env):
        r = httpx.post(
            f"{url}/episodes",
            json={
                "scenario": "default",
                "overrides": {"duration_s": 120, "mode": "realtime", "agents": {"tele_selector": "greedy"}},
                "episode_id": "real",
            },
            headers=auth,
            timeout=30,
        )
        assert r.status_code == 201, r.text
        time.sleep(8.0)  # let the fleet fly a little
        link = httpx.get(f"{url}/episodes/real/viewer").json()
        assert link["live"], link
        state, bp, png, ok = inspect_viewer(link["viewer_url"], on_screen, timeout_s=150)
        (tmp_path / "viewer.png").write_bytes(png)
        assert ok, f"the viewer never showed the scene; last screenshot: {tmp_path / 'viewer.png'}"
        assert not glance_problems(state, bp), glance_problems(state, bp)
        if os.environ.get("SKYLANE_UPDATE_SCREENSHOT") == "1":
            shutil.copy(tmp_path / "viewer.png", DOCS_SHOT)
        httpx.post(f"{url}/episodes/real/stop", headers=auth, timeout=10)
