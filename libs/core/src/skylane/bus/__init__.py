"""Skylane's bus: the one place that owns Zenoh. See :mod:`skylane.bus.session`."""

from .errors import BusError, InvalidReply, NoResponder, RemoteError, RequestTimeout
from .liveliness import LiveSet
from .session import Bus, PendingReplies, Publisher, Querier, decode, encode
from .settings import DEFAULT_ROUTER_ENDPOINT, BusMode, BusSettings, LocalDispatch
from .stats import BusStats

__all__ = [
    "DEFAULT_ROUTER_ENDPOINT",
    "Bus",
    "BusError",
    "BusMode",
    "BusSettings",
    "BusStats",
    "InvalidReply",
    "LiveSet",
    "LocalDispatch",
    "NoResponder",
    "PendingReplies",
    "Publisher",
    "Querier",
    "RemoteError",
    "RequestTimeout",
    "decode",
    "encode",
]
