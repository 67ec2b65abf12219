"""Rerun recording streams that go away with their episode (issue 18, item 8).

The Rerun SDK (0.41) keeps every recording stream made from Python, with its batcher and worker threads,
until it is told to drop the orphaned ones (rerun-io/rerun#2116: "these recordings are never really
dropped, they are merely disconnected"). A gateway that records an episode per launch kept two streams per
episode — the recording and the one ``set_sinks(default_blueprint=…)`` makes for the blueprint — four
threads and ~6 MB each, for its whole life.

* :func:`set_sinks` does what ``rec.set_sinks(*sinks, default_blueprint=bp)`` does, with a blueprint stream
  of its own that it disconnects once the sinks have it (the sinks keep the blueprint's bytes);
* :func:`drop_orphaned` frees every stream nobody holds any more (call it when a recorder is closed).

Measured with ``bench/leaks.py``: docs/reliability.md.
"""

from __future__ import annotations

import gc
import logging

import rerun as rr
import rerun.blueprint as rrb

log = logging.getLogger("skylane.gateway.rerun_streams")

try:  # the SDK's native module: what rr.RecordingStream.set_sinks and the SDK's exit hook use
    import rerun_bindings as _bindings
    from rerun.recording_stream import RecordingStream as _RecordingStream
except ImportError:  # another build of the SDK: fall back to its own calls (and its streams stay)
    _bindings = None


def set_sinks(rec: rr.RecordingStream, sinks: list, blueprint: rrb.BlueprintLike) -> None:
    """Point ``rec`` at ``sinks`` with ``blueprint`` as the default one, leaving no blueprint stream behind."""
    app = rec.get_application_id() if hasattr(rec, "get_application_id") else None
    if _bindings is None or app is None:
        rec.set_sinks(*sinks, default_blueprint=blueprint)
        return
    stream = _RecordingStream._from_native(
        _bindings.new_blueprint(application_id=app, make_default=False, make_thread_default=False, default_enabled=True)
    )
    try:
        stream.set_time("blueprint", sequence=0)
        blueprint.to_blueprint()._log_to_stream(stream)
        memory = stream.memory_recording()
        _bindings.set_sinks(list(sinks), default_blueprint=memory.storage, recording=rec.to_native())
    finally:
        stream.disconnect()


def drop_orphaned() -> None:
    """Free the recording streams (and their threads) that no Python object holds any more."""
    gc.collect()  # a closed recorder's reference cycles: its stream must be unreferenced to count as orphaned
    if _bindings is None:
        return
    try:
        _bindings.flush_and_cleanup_orphaned_recordings()
    except Exception:  # never let the clean-up fail an episode's end
        log.warning("could not drop orphaned Rerun recordings", exc_info=True)
