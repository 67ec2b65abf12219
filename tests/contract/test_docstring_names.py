"""Every module (and module member) a docstring names exists, and so does every repository file it names.

Docstrings of the project's packages (schemas, libs, services) are read with ``ast``; what they name:

* dotted names ``skylane.a.b[.Member…]`` anywhere in the text: the longest prefix that is a module must
  import, and what follows must be its attributes;
* Sphinx references ``:mod:`` / ``:class:`` / ``:func:`` / ``:meth:`` / ``:data:`` with a relative target
  (``.rows``, ``.epochs.Epochs``), resolved against the docstring's own package;
* paths of repository files (``bench/loop.py``, ``tests/contract/test_contract.py``, ``docs/agents.md``).
"""

from __future__ import annotations

import ast
import importlib.util
import re
from pathlib import Path

import pytest
from names import DOTTED, PATH, ROOT, SOURCES, resolves

ROLE = re.compile(r":(?:mod|class|func|meth|data|attr|exc):`~?(\.[A-Za-z_][\w.]*)`")


def _modules() -> list[tuple[str, Path]]:
    out = []
    for src in SOURCES:
        for path in sorted(src.rglob("*.py")):
            rel = path.relative_to(src).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out.append((".".join(parts), path))
    return out


def _docstrings(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    nodes = [tree, *(n for n in ast.walk(tree) if isinstance(n, ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef))]
    return [d for d in (ast.get_docstring(n, clean=False) for n in nodes) if d]


def _named() -> list[tuple[str, str, str]]:
    """(file, kind, name) of everything the docstrings name."""
    out = []
    for module, path in _modules():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        where = str(path.relative_to(ROOT))
        for doc in _docstrings(path):
            for m in DOTTED.finditer(doc):
                out.append((where, "module", m.group(0).rstrip(".")))
            for m in ROLE.finditer(doc):
                out.append((where, "module", importlib.util.resolve_name(m.group(1), package)))
            for m in PATH.finditer(doc):
                out.append((where, "file", m.group(1)))
    return out


def test_docstrings_name_something():
    named = _named()
    assert len({n for _, k, n in named if k == "module"}) > 50 and any(k == "file" for _, k, _n in named)


@pytest.mark.parametrize("kind", ["module", "file"])
def test_every_name_a_docstring_gives_exists(kind):
    missing = []
    for where, k, name in _named():
        if k != kind:
            continue
        why = resolves(name) if kind == "module" else (None if (ROOT / name).exists() else "no such file")
        if why is not None:
            missing.append(f"{where}: {name} ({why})")
    assert not missing, "docstrings name what does not exist:\n" + "\n".join(sorted(set(missing)))
