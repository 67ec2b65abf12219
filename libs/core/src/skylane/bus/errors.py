"""Errors raised by the bus to its callers."""

from __future__ import annotations


class BusError(RuntimeError):
    """A bus operation failed."""


class RequestTimeout(BusError):
    """No reply arrived within the timeout."""


class NoResponder(BusError):
    """Nobody answers on that key expression."""


class RemoteError(BusError):
    """The responder refused the request; ``code`` and ``detail`` say why."""

    def __init__(self, key: str, code: str, detail: str) -> None:
        super().__init__(f"{key}: {code}: {detail}")
        self.key = key
        self.code = code
        self.detail = detail


class InvalidReply(BusError):
    """A reply arrived but did not validate against the expected model."""
