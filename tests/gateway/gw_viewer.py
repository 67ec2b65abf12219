"""What the Rerun web viewer itself shows, read in a real headless Chromium through the viewer's own control API.

The web viewer (``rerun_bindings``' wasm app, 0.41) keeps its ``WebHandle`` in a local variable; a script
injected before the page's own (:data:`HOOK`) keeps a reference when the page starts it. The handle answers
``viewer_state()`` (an encoded ``GetStateResponse``: recordings, their timelines, time ranges and time
cursor, the views) and ``viewer_control(bytes)`` (here only ``get_blueprint``: the active blueprint as
JSON). The protobuf messages are decoded by :func:`decode` with the few fields read here; field numbers
are those of ``rerun.viewer_control.v1alpha1`` as shipped in rerun-sdk 0.41.0 (the project pins it).
"""

from __future__ import annotations

import base64
import json
import time
from collections.abc import Callable

from gw_browser import _page

#: Keeps the viewer's WebHandle as ``window.__rerun`` when the page starts it.
HOOK = """(() => { const t = setInterval(() => {
  if (typeof wasm_bindgen !== 'undefined' && wasm_bindgen.WebHandle && !wasm_bindgen.WebHandle.__skylane) {
    const start = wasm_bindgen.WebHandle.prototype.start;
    wasm_bindgen.WebHandle.prototype.start = function (canvas) {
      window.__rerun = this;
      return start.call(this, canvas);
    };
    wasm_bindgen.WebHandle.__skylane = true; clearInterval(t);
  }}, 5); })();"""

_B64 = "(b => { let s = ''; for (const x of b) s += String.fromCharCode(x); return btoa(s); })"
_STATE_JS = f"(() => window.__rerun ? {_B64}(window.__rerun.viewer_state()) : '')()"
#: ViewerControlRequest{get_blueprint (field 12): GetBlueprintRequest{}} → ViewerControlResponse.
#: It answers at the viewer's next frame; a busy or not yet started viewer answers '' after 5 s.
_BLUEPRINT_JS = (
    "(async () => { if (!window.__rerun) return '';"
    " const reply = window.__rerun.viewer_control(new Uint8Array([0x62, 0])).catch(() => null);"
    " const none = new Promise(done => setTimeout(() => done(null), 5000));"
    f" const r = await Promise.race([reply, none]); return r ? {_B64}(r) : ''; }})()"
)

TIME_TYPE_DURATION_NS = 2
PLAY_STATE_FOLLOWING = 3

_TIMELINE = {1: ("name", "str", False)}
_TIME = {1: ("time", "int", False)}
_RANGE = {1: ("start", "int", False), 2: ("end", "int", False)}
_VIEWER_TIMELINE = {
    1: ("timeline", _TIMELINE, False),
    2: ("time_type", "int", False),
    3: ("time_range", _RANGE, False),
    4: ("current_time", _TIME, False),
}
_CURSOR = {1: ("timeline", _TIMELINE, False), 2: ("time_type", "int", False), 3: ("time", _TIME, False)}
_RECORDING = {
    1: ("store_id", "str", False),
    2: ("timelines", _VIEWER_TIMELINE, True),
    3: ("current_time", _CURSOR, False),
    5: ("play_state", "int", False),
}
_VIEW = {2: ("class", "str", False), 3: ("name", "str", False), 4: ("origin", "str", False)}
_LOADING = {1: ("name", "str", False), 2: ("status", "str", False)}
#: GetStateResponse
STATE = {
    2: ("active_store_id", "str", False),
    3: ("recordings", _RECORDING, True),
    5: ("views", _VIEW, True),
    6: ("viewer_version", "str", False),
    7: ("loading", _LOADING, True),
}
#: ViewerControlResponse{get_blueprint: GetBlueprintResponse}
BLUEPRINT = {12: ("get_blueprint", {1: ("blueprint_id", "str", False), 2: ("json", "str", False)}, False)}


def _varint(b: bytes, i: int) -> tuple[int, int]:
    n = shift = 0
    while True:
        x = b[i]
        i += 1
        n |= (x & 0x7F) << shift
        shift += 7
        if x < 0x80:
            return n, i


def decode(b: bytes, schema: dict) -> dict:
    """Protobuf wire format → dict, keeping the fields ``schema`` names ({number: (name, kind, repeated)}, kind
    "int" / "str" / a nested schema); absent fields stay absent (proto3 defaults)."""
    out: dict = {}
    i = 0
    while i < len(b):
        key, i = _varint(b, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(b, i)
            value = value - (1 << 64) if value >= 1 << 63 else value
        elif wire == 2:
            n, i = _varint(b, i)
            value, i = b[i : i + n], i + n
        elif wire in (1, 5):
            value, i = b[i : i + (8 if wire == 1 else 4)], i + (8 if wire == 1 else 4)
        else:
            raise ValueError(f"unsupported protobuf wire type {wire}")
        if number not in schema:
            continue
        name, kind, repeated = schema[number]
        if isinstance(kind, dict):
            value = decode(value, kind)
        elif kind == "str":
            value = value.decode()
        if repeated:
            out.setdefault(name, []).append(value)
        else:
            out[name] = value
    return out


def active_recording(state: dict) -> dict | None:
    for r in state.get("recordings", []):
        if r.get("store_id") == state.get("active_store_id"):
            return r
    return None


def timeline(recording: dict, name: str) -> dict | None:
    return next((t for t in recording.get("timelines", []) if t.get("timeline", {}).get("name") == name), None)


def inspect_viewer(
    url: str, ready: Callable[[dict, dict, bytes], bool], timeout_s: float = 90.0, size: tuple[int, int] = (1600, 900)
) -> tuple[dict, dict, bytes, bool]:
    """Open ``url`` (the Rerun web viewer) and poll every 2 s until ``ready(state, blueprint, png)``: the viewer's
    state (:data:`STATE`), its active blueprint ({blueprint entity: {archetype: {field: value}}}) and a
    screenshot. Returns the last (state, blueprint, png) and whether ``ready`` accepted them. Each DevTools call
    may take up to 90 s: a software-rendered viewer on a loaded machine paints slowly."""
    state: dict = {}
    bp: dict = {}
    png = b""
    with _page(url, size, init_script=HOOK) as (cdp, sid):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            time.sleep(2.0)
            raw = cdp.call("Runtime.evaluate", {"expression": _STATE_JS, "returnByValue": True}, sid, timeout_s=90)
            state = decode(base64.b64decode(raw.get("result", {}).get("value") or ""), STATE)
            raw = cdp.call(
                "Runtime.evaluate",
                {"expression": _BLUEPRINT_JS, "returnByValue": True, "awaitPromise": True},
                sid,
                timeout_s=90,
            )
            value = raw.get("result", {}).get("value")
            if isinstance(value, str) and value:
                text = decode(base64.b64decode(value), BLUEPRINT).get("get_blueprint", {}).get("json", "{}")
                bp = json.loads(text)
            shot = cdp.call("Page.captureScreenshot", {"format": "png"}, sid, timeout_s=90)
            png = base64.b64decode(shot["data"])
            if state and ready(state, bp, png):
                return state, bp, png, True
    return state, bp, png, False
