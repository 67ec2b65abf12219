"""What the name checks share (test_docstring_names.py, test_doc_names.py): how a ``skylane.*`` name and a
repository path are recognised in text, and whether a name resolves."""

from __future__ import annotations

import importlib
import importlib.util
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: Where the project's packages live (``<src>/skylane/<package>``).
SOURCES = [ROOT / "schemas" / "src", *sorted((ROOT / "libs").glob("*/src")), *sorted((ROOT / "services").glob("*/src"))]
#: The repository's top folders a path is recognised by.
TOP_DIRS = ("bench", "tests", "services", "libs", "schemas", "scripts", "docs", "docker")

#: ``skylane.a.b[.Member…]`` (not inside a path or a longer dotted name).
DOTTED = re.compile(r"(?<![\w./])skylane(?:\.[A-Za-z_]\w*)+")
#: A repository file under one of TOP_DIRS, by its extension.
PATH = re.compile(rf"(?<![\w./-])((?:{'|'.join(TOP_DIRS)})/[\w./-]*\w\.(?:py|md|yaml|json|sh|toml))\b")


def resolves(name: str) -> str | None:
    """None when ``name`` is an importable module, optionally followed by its attributes; else why not."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        mod_name = ".".join(parts[:i])
        try:
            spec = importlib.util.find_spec(mod_name)
        except (ModuleNotFoundError, ValueError):
            spec = None
        if spec is None:
            continue
        obj = importlib.import_module(mod_name)
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                return f"{mod_name} has no {'.'.join(parts[i:])}"
            obj = getattr(obj, attr)
        return None
    return "no such module"


def packages() -> dict[str, list[Path]]:
    """Each ``skylane`` package's folder(s), by package name (``sim`` → services/sim/src/skylane/sim)."""
    out: dict[str, list[Path]] = {}
    for src in SOURCES:
        for d in sorted((src / "skylane").iterdir()):
            if d.is_dir() and (d / "__init__.py").exists():
                out.setdefault(d.name, []).append(d)
    return out
