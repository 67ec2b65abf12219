"""Structured logs: one JSON object per line, with service, instance and any episode/tick given.

``SKYLANE_LOG_FORMAT=text`` makes a service log readable lines instead (``12:00:01.234 INFO  sim-0
skylane.sim: episode started  episode=ep-1 tick=0``), for a service run by hand in a terminal; the launcher
keeps its log files JSON (``SKYLANE_LOG_FORMAT=json`` for its children), for tools and tests that read them.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time

#: Environment variable choosing the format: ``json`` (default) or ``text``.
LOG_FORMAT_ENV = "SKYLANE_LOG_FORMAT"

_STD = set(logging.LogRecord("", 0, "", 0, "", (), None).__dict__) | {"message", "asctime"}


class JsonFormatter(logging.Formatter):
    def __init__(self, service: str, instance: str) -> None:
        super().__init__()
        self.service, self.instance = service, instance

    def format(self, record: logging.LogRecord) -> str:
        out = {
            "ts": round(time.time(), 6),
            "level": record.levelname.lower(),
            "service": self.service,
            "instance": self.instance,
            "logger": record.name,
            "event": record.getMessage(),
        }
        for k, v in record.__dict__.items():
            if k not in _STD and not k.startswith("_"):
                out[k] = v if isinstance(v, (str, int, float, bool, type(None))) else repr(v)
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, ensure_ascii=False)


class TextFormatter(logging.Formatter):
    """One readable line per record: local time, level, instance, logger, message, then the extra fields."""

    def __init__(self, service: str, instance: str) -> None:
        super().__init__()
        self.service, self.instance = service, instance

    def format(self, record: logging.LogRecord) -> str:
        t = time.localtime(record.created)
        stamp = f"{time.strftime('%H:%M:%S', t)}.{int(record.msecs):03d}"
        extra = "  ".join(f"{k}={v}" for k, v in record.__dict__.items() if k not in _STD and not k.startswith("_"))
        line = f"{stamp} {record.levelname:<7} {self.instance} {record.name}: {record.getMessage()}"
        if extra:
            line += f"  {extra}"
        if record.exc_info:
            line += "\n" + self.formatException(record.exc_info)
        return line


def log_format() -> str:
    """``json`` or ``text`` from ``SKYLANE_LOG_FORMAT``; a ValueError naming the variable otherwise."""
    fmt = os.environ.get(LOG_FORMAT_ENV, "json").strip().lower() or "json"
    if fmt not in ("json", "text"):
        raise ValueError(f"{LOG_FORMAT_ENV}={fmt!r}: use json (default) or text")
    return fmt


def configure_logging(service: str, instance: str, level: str = "INFO") -> None:
    """Route every logger to stderr as JSON lines (or text lines: ``SKYLANE_LOG_FORMAT``). Call once, in
    ``main()``."""
    handler = logging.StreamHandler(sys.stderr)
    formatter = TextFormatter if log_format() == "text" else JsonFormatter
    handler.setFormatter(formatter(service, instance))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
