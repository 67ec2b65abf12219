"""Errors of the command line as one or two lines for a person; the traceback only with ``skylane --debug``.

Every ``skylane`` command runs inside :class:`ShortErrors` (the root group's ``invoke``): a usage error
(bad option value, unknown option), a :class:`CliError` (bad input the command found: a scenario file, a
``--set``, no stack to talk to) or any other exception is printed to stderr as ``error: …`` in at most two
lines, and the command exits non-zero (2 for usage errors, 1 otherwise). ``--debug`` (or
``SKYLANE_DEBUG=1``) re-raises instead, with the whole traceback.
"""

from __future__ import annotations

import os
import sys

import typer
from pydantic import ValidationError
from typer.core import TyperGroup

from skylane.launcher.local import ServiceStartError
from skylane.schemas.overrides import OverrideError, describe

DEBUG_KEY = "skylane.debug"


class CliError(Exception):
    """Input the command cannot use. The message (one or two lines) names the file/field and the fix."""


#: Errors whose message is written for a person: printed as they are, without their type's name.
PLAIN = (CliError, OverrideError, ServiceStartError)


def debug_enabled(ctx: typer.Context | None) -> bool:
    if os.environ.get("SKYLANE_DEBUG", "").strip().lower() in ("1", "true", "yes"):
        return True
    return bool(ctx is not None and ctx.find_root().meta.get(DEBUG_KEY))


def explain(exc: BaseException) -> str:
    """At most two lines saying what went wrong (and the fix, when the message knows it)."""
    if isinstance(exc, typer.TyperException):  # click's usage errors (typer vendors click)
        ctx = getattr(exc, "ctx", None)
        hint = f"\n  (see: {ctx.command_path} --help)" if ctx is not None else ""
        return f"{exc.format_message()}{hint}"
    if isinstance(exc, PLAIN):
        text = str(exc)
    elif isinstance(exc, ValidationError):
        text = describe(exc)
    else:
        text = f"{type(exc).__name__}: {exc}".strip()
    lines = [ln for ln in text.splitlines() if ln.strip()] or [type(exc).__name__]
    if len(lines) > 2:
        lines = [lines[0], f"  … {len(lines) - 1} more line(s): run with skylane --debug … for all of it"]
    elif not isinstance(exc, (*PLAIN, ValidationError)) and len(lines) == 1:
        lines.append("  (run with skylane --debug … for the traceback)")
    return "\n".join(lines)


class ShortErrors(TyperGroup):
    """The root command group: errors of any subcommand as :func:`explain` says them."""

    def invoke(self, ctx: typer.Context):
        try:
            return super().invoke(ctx)
        except (typer.Exit, typer.Abort, KeyboardInterrupt):
            raise
        except Exception as exc:
            if debug_enabled(ctx):
                raise
            print(f"error: {explain(exc)}", file=sys.stderr, flush=True)
            raise typer.Exit(getattr(exc, "exit_code", 1) if isinstance(exc, typer.TyperException) else 1) from None
