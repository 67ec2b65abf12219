"""What the Markdown docs name exists: repository paths and links, ``skylane.*`` modules, scenario keys,
environment variables, and commands with their options (the docstrings' sibling check is
test_docstring_names.py).

The docs are README.md, docs/*.md and every service's and library's README.md. What they name:

* paths under a top folder (``bench/loop.py``, ``services/sim/``, ``tests/sim/sim_reference.py``) and paths
  inside a package (``uav_agent/host.py``, ``sim/kernels/pairs.py``): the file or folder exists; a glob
  (``schemas/json/*.json``) matches at least one; a placeholder (``<name>``) is not checked;
* scenario keys in backticks (```agents.joint.period_ticks```, ```sim.traffic: corridor```): a field path of
  :class:`skylane.schemas.ScenarioConfig`;
* environment variables ``SKYLANE_…``: a settings class reads it (prefix + field) or the code, a script, a
  compose file or an image names it;
* relative Markdown links (``[how](docs/results.md#how-these-numbers-were-made)``): the file exists and the anchor is
  one of its headings;
* a bare Python file in backticks (```host_kernel.py```): some file of the repository has that name;
* dotted names ``skylane.a.b[.Member…]``: as in the docstrings, the module imports and has the members;
  a private name in backticks (```_act_joint```, ```Episode._loop```): some package module defines it;
* command lines ``skylane …`` / ``.venv/bin/skylane …`` in code (fenced blocks and inline spans): every
  word up to the command is a (sub)command of the ``skylane`` CLI and every ``--option`` is one of it;
  ``bench/….py`` / ``scripts/….sh`` lines: every ``--option`` appears in that script's source; ``make T``:
  the Makefile has target T.

URLs are left out, and so are names of files a user or a run creates (no top folder, no package prefix:
``runs/…``, ``metrics.json``).
"""

from __future__ import annotations

import importlib
import re
import shlex
import subprocess
import typing
from pathlib import Path

import pytest
import typer.main
from names import DOTTED, ROOT, SOURCES, TOP_DIRS, packages, resolves
from pydantic import BaseModel

from skylane.cli import app
from skylane.schemas import ScenarioConfig

THIS = str(Path(__file__).resolve().relative_to(ROOT))
DOCS = [
    ROOT / "README.md",
    *sorted((ROOT / "docs").glob("*.md")),
    *sorted(ROOT.glob("services/*/README.md")),
    *sorted(ROOT.glob("libs/*/README.md")),
]
URL = re.compile(r"[a-z][a-z0-9+.-]*://[^\s)>\]`'\"]+")
TOP_PATH = re.compile(rf"(?<![\w./-])((?:{'|'.join(TOP_DIRS)}|\.ci)/[\w./*<>{{}},-]*[\w/*>}}])")
PACKAGE_PATH = re.compile(
    rf"(?<![\w./-])((?:{'|'.join(sorted(packages()))})/(?:[\w-]+/)*[\w-]+\.(?:py|yaml|json|md|txt))\b"
)
BARE_PY = re.compile(r"`([A-Za-z_]\w*\.py)`")
FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.M | re.S)
INLINE = re.compile(r"`([^`\n]+)`")
COMMAND = re.compile(r"(?:^|&&|;|\$)\s*(?:\.venv/bin/)?skylane\s+([^\n]*)")
SCRIPT = re.compile(r"(?:^|\s)((?:bench|scripts)/[\w/-]+\.(?:py|sh))((?:\s+[^\s|;&>#]+)*)")
SCRIPT_OPTION = re.compile(r"(?<![\w-])(--[a-z][\w-]*)")
CONFIG_KEY = re.compile(r"`(?:scenario\.)?([a-z_]+(?:\.[a-z_]\w*)+)(?:[: =][^`]*)?`")
FILE_SUFFIX = re.compile(r"\.(?:py|md|yaml|yml|json|csv|sh|toml|txt|png|pt|rrd|sqlite3?|jsonl)$")
ENV = re.compile(r"\b(SKYLANE_[A-Z0-9_]*[A-Z0-9])\b")
#: The modules that hold the settings classes (``pydantic_settings.BaseSettings``) of the services and core.
SETTINGS_MODULES = (
    "skylane.runtime.config",
    "skylane.runtime.service",
    "skylane.bus.settings",
    "skylane.channel.service",
    "skylane.gateway.settings",
    "skylane.haps_meta.service",
    "skylane.memory_store.service",
    "skylane.sim.service",
    "skylane.uav_agent.service",
)
PRIVATE = re.compile(r"`(?:[A-Za-z]\w*\.)?(_[a-z]\w*)(?:\(\))?`")
MAKE = re.compile(r"(?:^|&&|;|\$)\s*make\s+([a-z][\w-]*)")
LINK = re.compile(r"\]\(([^)\s]+)\)")
HEADING = re.compile(r"^#+ (.*)$", re.M)
#: Where a command line ends.
ENDS = {"|", "||", "&&", ";", "&", ">", ">>", "2>", "2>&1", "<"}


def _text(path: Path) -> str:
    return URL.sub(" ", path.read_text())


def _code(text: str) -> list[str]:
    """Every line of the fenced blocks (continuations joined) and every inline code span."""
    fenced = [b.replace("\\\n", " ") for b in FENCE.findall(text)]
    rest = FENCE.sub(" ", text)
    return [line for b in fenced for line in b.splitlines()] + INLINE.findall(rest)


def _tracked() -> set[str]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return set(out.split())


def _path_exists(p: str) -> str | None:
    if "<" in p or "{" in p:
        return None  # a placeholder: skylane/<pkg>/, {a,b}
    if "*" in p:
        return None if next(ROOT.glob(p), None) is not None else "the glob matches nothing"
    return None if (ROOT / p).exists() else "no such file or folder"


def _package_path_exists(p: str) -> str | None:
    pkg, _, rest = p.partition("/")
    if (ROOT / p).exists() or any((d / rest).exists() for d in packages()[pkg]):
        return None  # (schemas/ is a top folder and a package)
    return "no such file in the package"


def _words(line: str) -> list[str]:
    try:
        return shlex.split(line, comments=True)
    except ValueError:
        return line.split()


def _options(cmd) -> dict[str, bool]:
    """The options of a (click) command → whether each takes a value."""
    out = {"--help": False}
    for p in cmd.params:
        takes = getattr(p, "param_type_name", "") == "option" and not p.is_flag and not p.count
        for o in (*p.opts, *getattr(p, "secondary_opts", ())):
            out[o] = takes
    return out


def _command_problem(words: list[str], root) -> str | None:
    """None when ``skylane WORDS`` names a command of the CLI with options it has; else what is wrong."""
    cmd, path = root, ["skylane"]
    i = 0
    while i < len(words):
        w = words[i]
        if w in ENDS or w.startswith(("#", ">", "2>")):
            break
        if w.startswith("-"):
            name = w.split("=", 1)[0]
            opts = _options(cmd)
            if name not in opts:
                return f"{' '.join(path)} has no option {name}"
            i += 2 if opts[name] and "=" not in w else 1
            continue
        if hasattr(cmd, "list_commands"):  # a group (typer's own click)
            if w.isupper() or w.startswith(("<", "[", "…")) or w in ("...", "…"):
                break  # a placeholder for the command
            sub = cmd.get_command(cmd.context_class(cmd), w)
            if sub is None:
                return f"{' '.join(path)} has no command {w!r}"
            cmd, path = sub, [*path, w]
        i += 1
    return None


def _slug(heading: str) -> str:
    """A heading's anchor as GitHub writes it: lower case, punctuation dropped, spaces → hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _link_problem(doc: Path, target: str) -> str | None:
    """None when a relative Markdown link of ``doc`` reaches a file, and its #anchor a heading of it."""
    path, _, anchor = target.partition("#")
    dest = (doc.parent / path) if path else doc
    if not dest.exists():
        return "no such file or folder"
    if anchor and dest.suffix == ".md" and anchor not in {_slug(h) for h in HEADING.findall(dest.read_text())}:
        return f"{dest.name} has no heading #{anchor}"
    return None


def _script_options(line: str) -> list[tuple[str, str | None]]:
    """(``script --option``, why not or None) for each option a ``bench/`` / ``scripts/`` call in ``line`` passes:
    the option must appear in the script's source (its argparse or case table)."""
    out = []
    for m in SCRIPT.finditer(line):
        script = ROOT / m.group(1)
        source = script.read_text() if script.is_file() else ""
        for opt in SCRIPT_OPTION.findall(m.group(2)):
            out.append((f"{m.group(1)} {opt}", None if opt in source else f"{m.group(1)} does not define {opt}"))
    return out


def _config_problem(key: str) -> str | None:
    """None when ``key`` (``agents.joint.period_ticks``) is a field path of the scenario; else why not."""
    model: type[BaseModel] = ScenarioConfig
    parts = key.split(".")
    for i, name in enumerate(parts):
        field = model.model_fields.get(name)
        if field is None:
            return f"the scenario has no field {'.'.join(parts[: i + 1])}"
        if i < len(parts) - 1:
            inner = _section(field.annotation)
            if inner is None:  # a mapping (agents.decoder_gains.<name>) or a leaf
                return None if "dict" in str(field.annotation).lower() else f"{'.'.join(parts[: i + 1])} is a value"
            model = inner
    return None


def _section(annotation) -> type[BaseModel] | None:
    """The pydantic model inside a field's annotation (``X``, ``X | None``), if any."""
    for a in (annotation, *typing.get_args(annotation)):
        if isinstance(a, type) and issubclass(a, BaseModel):
            return a
    return None


def _environment_names() -> set[str]:
    """Every environment variable the stack reads: a settings class's prefix + field, or a name written in the
    code, scripts, compose files or images."""
    from pydantic_settings import BaseSettings

    names = set()
    for module in SETTINGS_MODULES:
        for obj in vars(importlib.import_module(module)).values():
            if isinstance(obj, type) and issubclass(obj, BaseSettings) and obj is not BaseSettings:
                prefix = obj.model_config.get("env_prefix", "")
                names |= {(prefix + f).upper() for f in obj.model_fields}
    readers = (".py", ".sh", ".yaml", ".yml", "Dockerfile", "Makefile", ".toml", ".json5")
    for f in _tracked():
        if (f.endswith(readers) or f == ".ci/run") and not f.startswith("docs/") and f != THIS:
            names |= set(ENV.findall((ROOT / f).read_text(errors="replace")))
    return names


def _private_names() -> set[str]:
    """Every ``_name`` a package module defines (function, class, assignment, attribute of ``self``)."""
    found = re.compile(r"(?:def |class |self\.|^\s*)(_[a-z]\w*)\s*[(:=]", re.M)
    return {n for src in SOURCES for f in src.rglob("*.py") for n in found.findall(f.read_text())}


def _named() -> list[tuple[str, str, str, str | None]]:
    """(doc, kind, name, why it does not resolve or None) of everything the docs name."""
    root = typer.main.get_command(app)
    tracked = {Path(f).name for f in _tracked()}
    defined = _private_names()
    env = _environment_names()
    targets = set(re.findall(r"^([a-z][\w-]*):", (ROOT / "Makefile").read_text(), re.M))
    out = []
    for doc in DOCS:
        where = str(doc.relative_to(ROOT))
        text = _text(doc)
        for m in LINK.finditer(text):
            out.append((where, "path", m.group(1), _link_problem(doc, m.group(1))))
        for m in TOP_PATH.finditer(text):
            out.append((where, "path", m.group(1), _path_exists(m.group(1))))
        for m in PACKAGE_PATH.finditer(text):
            out.append((where, "path", m.group(1), _package_path_exists(m.group(1))))
        for m in BARE_PY.finditer(text):
            out.append((where, "path", m.group(1), None if m.group(1) in tracked else "no file has that name"))
        for m in CONFIG_KEY.finditer(text):
            key = m.group(1)
            if key.split(".")[0] in ScenarioConfig.model_fields and not FILE_SUFFIX.search(key):
                out.append((where, "config", key, _config_problem(key)))
        for name in sorted(set(ENV.findall(text))):
            out.append((where, "config", name, None if name in env else "no setting or code reads it"))
        for m in PRIVATE.finditer(text):
            why = None if m.group(1) in defined else "no package module defines it"
            out.append((where, "module", m.group(1), why))
        for m in DOTTED.finditer(text):
            name = m.group(0).rstrip(".")
            out.append((where, "module", name, resolves(name)))
        for line in _code(text):
            for m in COMMAND.finditer(line):
                words = _words(m.group(1))
                out.append((where, "command", "skylane " + " ".join(words), _command_problem(words, root)))
            out.extend((where, "command", name, why) for name, why in _script_options(line))
            for m in MAKE.finditer(line):
                why = None if m.group(1) in targets else "the Makefile has no such target"
                out.append((where, "command", f"make {m.group(1)}", why))
    return out


def test_docs_name_something():
    named = _named()
    kinds = {k for _, k, _n, _w in named}
    assert kinds == {"path", "module", "command", "config"} and len(named) > 100


@pytest.mark.parametrize("kind", ["path", "module", "command", "config"])
def test_every_name_the_docs_give_exists(kind):
    missing = [f"{where}: {name} ({why})" for where, k, name, why in _named() if k == kind and why is not None]
    assert not missing, "the docs name what does not exist:\n" + "\n".join(sorted(set(missing)))


def test_the_command_check_fails_on_what_the_cli_lacks():
    root = typer.main.get_command(app)
    assert _command_problem(["lab", "train", "tele-ddqn", "--episodes", "3"], root) is None
    assert "no command 'train'" in _command_problem(["train", "ddqn"], root)
    assert "no option --no-such" in _command_problem(["episode", "run", "default", "--no-such"], root)
    assert [why for _, why in _script_options(".venv/bin/python bench/loop.py --m-sweep")] == [None]
    assert "does not define --no-such" in _script_options("python bench/loop.py --no-such 3")[0][1]


def test_the_path_and_module_checks_fail_on_what_is_gone():
    assert _path_exists("services/sim/src/skylane/sim/kernel.py") is not None  # split into sim/kernels/
    assert _path_exists("services/sim/src/skylane/sim/kernels/") is None
    assert _path_exists("schemas/json/*.json") is None and _path_exists("schemas/json/*.nothing") is not None
    assert _package_path_exists("sim/kernel.py") is not None and _package_path_exists("sim/kernels/pairs.py") is None
    assert _link_problem(ROOT / "docs" / "lab.md", "results.md#how-these-numbers-were-made") is None
    assert "no heading #sweep" in _link_problem(ROOT / "docs" / "lab.md", "benchmarks.md#sweep")
    assert _config_problem("agents.joint.period_ticks") is None and _config_problem("sim.traffic") is None
    assert "no field agents.no_such" in _config_problem("agents.no_such")
    assert {"SKYLANE_SIM_RUNS_DIR", "SKYLANE_BUS_CONNECT"} <= _environment_names()
    assert "SKYLANE_SIM_NO_SUCH" not in _environment_names()
    assert "_loop" in _private_names() and "_act_joint" not in _private_names()
    assert resolves("skylane.sim.kernel") is not None and resolves("skylane.sim.kernels.pairs.neighbour_lists") is None
