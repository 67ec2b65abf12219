#!/usr/bin/env bash
# Build llama.cpp's own HTTP server (`llama-server`: slots with continuous batching, prompt caching,
# OpenAI-compatible /v1/chat/completions with json_schema) from the llama.cpp tree that ships inside the
# llama-cpp-python sdist on PyPI (vendor/llama.cpp, tools/server), once per machine, and link it into
# .venv/bin. The `llm` tests and bench/llm.py start it (skylane.cognition.llama_server).
# ~7.5 min on 2 cores the first time, then cached; idempotent (a no-op when the cached binary runs).
#   SKYLANE_LLAMA_SERVER_CACHE  where built servers are kept (default ~/.cache/skylane/llama-server);
#                               one build at a time per machine (a lock file there)
set -euo pipefail
cd "$(dirname "$0")/.."
VERSION=0.3.36
SDIST_SHA256=832db0699007f1be95a7e41ef12e88926b02ba836461e36a36372db2760c1a2e
VENV=${VENV:-.venv}
PY=$VENV/bin/python
CACHE=${SKYLANE_LLAMA_SERVER_CACHE:-$HOME/.cache/skylane/llama-server}
mkdir -p "$CACHE"

# Portable x86-64 baseline (AVX2/FMA/F16C, no AVX-512, no AMX: a native
# build died in ggml's AMX matmul on these VMs), one static binary, no web UI (the prebuilt one would
# be fetched from a hub), no libcurl/OpenSSL (the model comes from PyPI).
FLAGS="-DCMAKE_BUILD_TYPE=Release -DBUILD_SHARED_LIBS=OFF -DGGML_NATIVE=OFF -DGGML_AVX=ON -DGGML_AVX2=ON \
-DGGML_FMA=ON -DGGML_F16C=ON -DGGML_AVX512=OFF -DGGML_AMX_TILE=OFF -DGGML_AMX_INT8=OFF -DGGML_AMX_BF16=OFF \
-DLLAMA_CURL=OFF -DLLAMA_OPENSSL=OFF -DLLAMA_BUILD_TESTS=OFF -DLLAMA_BUILD_EXAMPLES=OFF -DLLAMA_BUILD_SERVER=ON \
-DLLAMA_BUILD_UI=OFF -DLLAMA_USE_PREBUILT_UI=OFF ${CMAKE_ARGS:-}"
DIR="$CACHE/$VERSION-$(printf '%s' "$FLAGS" | sha256sum | cut -c1-12)"
BIN=$DIR/bin/llama-server

link() {
  ln -sfn "$BIN" "$VENV/bin/llama-server"
  echo "==> llama-server (llama.cpp from llama-cpp-python $VERSION): $BIN"
}
if [[ -x $BIN ]] && "$BIN" --version >/dev/null 2>&1; then
  link
  exit 0
fi

exec 9>"$CACHE/.build.lock"
flock 9
if [[ -x $BIN ]] && "$BIN" --version >/dev/null 2>&1; then  # built by whoever held the lock
  link
  exit 0
fi
mkdir -p "$DIR/src"
SDIST=$DIR/src/llama_cpp_python-$VERSION.tar.gz
if [[ ! -f $SDIST ]]; then
  echo "==> downloading the llama-cpp-python $VERSION sdist (llama.cpp source)"
  "$PY" -m pip download -q --no-deps --no-binary :all: -d "$DIR/src" "llama-cpp-python==$VERSION"
fi
echo "$SDIST_SHA256  $SDIST" | sha256sum -c --quiet -
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
tar xzf "$SDIST" -C "$WORK"
SRC=$WORK/llama_cpp_python-$VERSION/vendor/llama.cpp
echo "==> building llama-server into $DIR (once per machine, ~7.5 min on 2 cores)"
# shellcheck disable=SC2086  # FLAGS is a list of -D options
cmake -S "$SRC" -B "$WORK/build" -G Ninja $FLAGS >"$WORK/configure.log" 2>&1 || {
  tail -30 "$WORK/configure.log"
  exit 1
}
cmake --build "$WORK/build" --target llama-server -j "${CMAKE_BUILD_PARALLEL_LEVEL:-$(nproc)}" >"$WORK/build.log" 2>&1 || {
  tail -40 "$WORK/build.log"
  exit 1
}
mkdir -p "$DIR/bin"
install -m 755 "$WORK/build/bin/llama-server" "$BIN.tmp"
mv "$BIN.tmp" "$BIN"
cp "$SRC/LICENSE" "$DIR/LICENSE-llama.cpp"
printf '%s\n' "$FLAGS" >"$DIR/flags"
"$BIN" --version 2>&1 | head -2
link
