"""The ``skylane`` command line."""

from .app import app

__all__ = ["app"]
