"""The third-party requirements of Skylane packages, read from their pyproject.toml files alone.

Used by every Dockerfile (build stage, python 3.11's tomllib, no other import) so that the slow ``pip install``
of numpy, torch, rerun-sdk, ... is a layer of its own that depends only on the pyproject files: a change to a
source file then rebuilds only the small ``pip install --no-deps`` layer of the Skylane packages.

    python deps.py [--build] DIR...

prints one requirement a line: the ``[project] dependencies`` of every DIR/pyproject.toml without the Skylane
packages themselves (``skylane-*``, installed from source afterwards), or with ``--build`` their
``[build-system] requires`` (hatchling: installed into the build stage so the no-deps install needs no
isolated build environment from PyPI). Duplicates are printed once, in first-seen order.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

LOCAL = re.compile(r"^skylane-[a-z0-9-]+$")


def requirements(dirs: list[Path], build: bool = False) -> list[str]:
    out: list[str] = []
    for d in dirs:
        meta = tomllib.loads((d / "pyproject.toml").read_text())
        reqs = meta["build-system"]["requires"] if build else meta["project"].get("dependencies", [])
        for req in reqs:
            name = re.split(r"[<>=!~;\[ @]", req, maxsplit=1)[0].strip().lower().replace("_", "-")
            if not LOCAL.match(name) and req not in out:
                out.append(req)
    return out


def main(argv: list[str]) -> int:
    build = "--build" in argv
    dirs = [Path(a) for a in argv if a != "--build"]
    if not dirs:
        print("usage: python deps.py [--build] DIR...  (directories holding a pyproject.toml)", file=sys.stderr)
        return 2
    missing = [str(d / "pyproject.toml") for d in dirs if not (d / "pyproject.toml").is_file()]
    if missing:
        print(f"deps.py: no {', '.join(missing)}: COPY it into the build stage first", file=sys.stderr)
        return 2
    print("\n".join(requirements(dirs, build)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
