#!/usr/bin/env bash
# Install llama-cpp-python[server] (the real CPU LLM server the `llm` tests talk to) into .venv.
# PyPI ships it as source only and compiling llama.cpp takes ~7-10 min on 2 cores, so the wheel is
# built once per machine into a cache dir and reused by every later run (fresh clones included).
# Idempotent: a no-op when the pinned version is already importable from .venv.
#   SKYLANE_WHEEL_CACHE  where built wheels are kept (default ~/.cache/skylane/wheels)
set -euo pipefail
cd "$(dirname "$0")/.."
VERSION=0.3.36
VENV=${VENV:-.venv}
PY=$VENV/bin/python
CACHE=${SKYLANE_WHEEL_CACHE:-$HOME/.cache/skylane/wheels}
mkdir -p "$CACHE"

if "$PY" -c "import llama_cpp, sys; sys.exit(llama_cpp.__version__ != '$VERSION')" 2>/dev/null; then
  exit 0
fi
# One build at a time per machine: parallel CI runs or engineers wait for the first to finish.
exec 9>"$CACHE/.llama-build.lock"
flock 9
shopt -s nullglob
wheels=("$CACHE"/llama_cpp_python-"$VERSION"-*.whl)
if ((${#wheels[@]} == 0)); then
  echo "==> building llama-cpp-python $VERSION wheel into $CACHE (once per machine, ~10 min)"
  # Only the library: no tests, examples, tools or libcurl (the model comes from PyPI, not a hub).
  CMAKE_ARGS="-DLLAMA_BUILD_TESTS=OFF -DLLAMA_BUILD_EXAMPLES=OFF -DLLAMA_BUILD_TOOLS=OFF -DLLAMA_BUILD_SERVER=OFF -DLLAMA_CURL=OFF -DGGML_NATIVE=ON ${CMAKE_ARGS:-}" \
    CMAKE_BUILD_PARALLEL_LEVEL=${CMAKE_BUILD_PARALLEL_LEVEL:-$(nproc)} \
    "$PY" -m pip wheel -q --no-deps --no-binary llama-cpp-python -w "$CACHE" "llama-cpp-python==$VERSION"
fi
echo "==> installing llama-cpp-python[server] $VERSION from $CACHE"
"$PY" -m pip install -q --find-links "$CACHE" --only-binary llama-cpp-python "llama-cpp-python[server]==$VERSION"
