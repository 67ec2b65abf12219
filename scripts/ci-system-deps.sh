#!/usr/bin/env bash
# System packages the tests need: a real browser for the viewer and /docs tests (chromium), a C++
# compiler for the llama.cpp build of `make install-llm` (g++), openssl, and iproute2 as root (tests/mesh). Idempotent; `make test` runs it first.
# As root it installs what is missing (Debian/Ubuntu: apt-get); otherwise it stops at once with the exact
# command to run.
set -euo pipefail
need=()
command -v chromium >/dev/null || need+=(chromium)
command -v c++ >/dev/null || need+=(g++)
command -v openssl >/dev/null || need+=(openssl) # test certificates (tests/bus/test_acl_tls.py, tests/mesh)
# The meshed-router tests make network namespaces (ip netns), which needs root: as root iproute2 is installed,
# otherwise those tests skip and say why.
[[ $(id -u) -ne 0 ]] || command -v ip >/dev/null || need+=(iproute2)
((${#need[@]})) || exit 0
cmd="apt-get update && apt-get install -y --no-install-recommends ${need[*]}"
if [[ $(id -u) -ne 0 ]]; then
  echo "missing system packages for the tests: ${need[*]}" >&2
  echo "install them as root, then rerun: sudo sh -c '$cmd'" >&2
  exit 1
fi
if ! command -v apt-get >/dev/null; then
  echo "missing system packages for the tests: ${need[*]} (no apt-get here: install them with this system's package manager)" >&2
  exit 1
fi
echo "==> installing system packages for the tests: ${need[*]}"
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
