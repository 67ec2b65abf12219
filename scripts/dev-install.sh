#!/usr/bin/env bash
# Install the whole repository for development into .venv (editable installs of every package).
# Idempotent: does nothing when the packages' metadata has not changed since the last run.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || PY=python3
VENV=.venv
PKGS=(schemas libs/core libs/cognition services/sim services/channel services/uav-agent services/haps-meta services/memory-store services/gateway libs/lab)
# Optional extras the tests need, per package: lab[ray] = Ray for `skylane lab sweep --ray` (tests/lab).
declare -A EXTRAS=([libs/lab]=ray)

stamp_now() { cat requirements-dev.txt scripts/dev-install.sh "${PKGS[@]/%//pyproject.toml}" | sha256sum | cut -d' ' -f1; }

if [[ -x $VENV/bin/python && -f $VENV/.skylane-stamp && "$(cat $VENV/.skylane-stamp)" == "$(stamp_now)" ]]; then
  exit 0
fi
echo "==> installing Skylane into $VENV"
[[ -x $VENV/bin/python ]] || "$PY" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
# torch first and pinned: the CPU build of 2.13.0 is on this machine's wheel store; other versions
# would pull multi-GB CUDA builds.
"$VENV/bin/python" -m pip install -q "torch==2.13.0"
args=()
for p in "${PKGS[@]}"; do args+=(-e "$p${EXTRAS[$p]:+[${EXTRAS[$p]}]}"); done
"$VENV/bin/python" -m pip install -q -r requirements-dev.txt "${args[@]}"
stamp_now > "$VENV/.skylane-stamp"
echo "==> done"
