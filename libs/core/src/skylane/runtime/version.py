"""The one version source: the software version and the code's git commit, stamped on every output.

``code_version()`` is what metrics.json, a sweep's episodes.jsonl and every results file carry, so a
number can always be traced to the code that made it. The commit comes from, in order: the environment
variable ``SKYLANE_GIT_COMMIT`` (set it in a container image built without ``.git``, with
``SKYLANE_GIT_DIRTY=0|1``), then ``git`` run in the source tree of this package (an editable install in a
checkout), else ``None`` (an installed wheel outside a checkout: only the package version is known).
"""

from __future__ import annotations

import os
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from pydantic import BaseModel, ConfigDict


class CodeVersion(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    version: str
    commit: str | None = None
    dirty: bool | None = None

    @property
    def label(self) -> str:
        """``0.1.0+abc1234`` / ``0.1.0+abc1234.dirty`` / ``0.1.0`` — one string for tables and keys."""
        if self.commit is None:
            return self.version
        return f"{self.version}+{self.commit[:12]}{'.dirty' if self.dirty else ''}"


def _package_version() -> str:
    try:
        return metadata.version("skylane-core")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=5, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


@lru_cache(maxsize=1)
def code_version() -> CodeVersion:
    """The version of the running code (computed once per process)."""
    version = _package_version()
    env_commit = os.environ.get("SKYLANE_GIT_COMMIT")
    if env_commit:
        dirty = os.environ.get("SKYLANE_GIT_DIRTY")
        return CodeVersion(version=version, commit=env_commit, dirty=None if dirty is None else dirty == "1")
    here = Path(__file__).resolve().parent
    commit = _git(["rev-parse", "HEAD"], here)
    if not commit:
        return CodeVersion(version=version)
    # Tracked files only: results/ and runs/ are ignored, untracked scratch files do not make code dirty.
    status = _git(["status", "--porcelain", "--untracked-files=no"], here)
    return CodeVersion(version=version, commit=commit, dirty=bool(status) if status is not None else None)
