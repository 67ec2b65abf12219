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

STAMP=$VENV/.llama-wheel-stamp
if [[ -f $STAMP && "$(cat "$STAMP")" == "$(sha256sum "$0" | cut -c1-16)" ]] \
  && "$PY" -c "import llama_cpp, sys; sys.exit(llama_cpp.__version__ != '$VERSION')" 2>/dev/null; then
  exit 0
fi
# One build at a time per machine: parallel CI runs or engineers wait for the first to finish.
exec 9>"$CACHE/.llama-build.lock"
flock 9
# Only the library (no tests, examples, tools, libcurl: the model comes from PyPI, not a hub), built
# for a portable x86-64 baseline (AVX2/FMA/F16C) without AMX: CPUs of these VMs advertise AMX but
# ggml's AMX matmul dies with a general protection fault on the first request (seen with a native build).
FLAGS="-DLLAMA_BUILD_TESTS=OFF -DLLAMA_BUILD_EXAMPLES=OFF -DLLAMA_BUILD_TOOLS=OFF -DLLAMA_BUILD_SERVER=OFF \
-DLLAMA_CURL=OFF -DGGML_NATIVE=OFF -DGGML_AVX=ON -DGGML_AVX2=ON -DGGML_FMA=ON -DGGML_F16C=ON \
-DGGML_AVX512=OFF -DGGML_AMX_TILE=OFF -DGGML_AMX_INT8=OFF -DGGML_AMX_BF16=OFF ${CMAKE_ARGS:-}"
# One cache folder per (version, flags): a wheel built with other flags is never picked up (and pip's
# own wheel cache, which ignores CMAKE_ARGS, is bypassed).
DIR="$CACHE/$VERSION-$(printf '%s' "$FLAGS" | sha256sum | cut -c1-12)"
mkdir -p "$DIR"
shopt -s nullglob
wheels=("$DIR"/llama_cpp_python-"$VERSION"-*.whl)
if ((${#wheels[@]} == 0)); then
  echo "==> building llama-cpp-python $VERSION wheel into $DIR (once per machine, ~10 min)"
  CMAKE_ARGS="$FLAGS" CMAKE_BUILD_PARALLEL_LEVEL=${CMAKE_BUILD_PARALLEL_LEVEL:-$(nproc)} \
    "$PY" -m pip wheel -q --no-cache-dir --no-deps --no-binary llama-cpp-python -w "$DIR" "llama-cpp-python==$VERSION"
fi
echo "==> installing llama-cpp-python[server] $VERSION from $DIR"
"$PY" -m pip install -q --force-reinstall --no-deps "$DIR"/llama_cpp_python-"$VERSION"-*.whl
"$PY" -m pip install -q --find-links "$DIR" --only-binary llama-cpp-python "llama-cpp-python[server]==$VERSION"
sha256sum "$0" | cut -c1-16 > "$STAMP"
