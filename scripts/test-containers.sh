#!/usr/bin/env bash
# make test-containers: build the six images and run the stack in containers on this machine, for real.
#
#   scripts/test-containers.sh [all | deps | config | base | build | up | episode | down | cache-state]   (default: all)
#
# all = deps, config, base, build, then up + health + one episode through the gateway + down (always torn down).
#   deps     root: apt-get install docker.io debootstrap docker-compose (Debian's Compose 1.29) when missing,
#            and start dockerd when none answers (log: /var/log/skylane-dockerd.log).
#   config   compose.yaml alone, with compose.pyrouter.yaml, with --profile llm / vllm and with compose.edge.yaml
#            through `config -q`.
#   base     a local base image, $BASE_TAG (default skylane/base:bookworm-py311), made with debootstrap +
#            docker import, cached per machine (rebuilt only with REBUILD_BASE=1): Debian bookworm with
#            python 3.11 as `python`, pip, and this machine's CA bundle. Set BASE_IMAGE=python:3.11-slim-bookworm
#            (or any image that provides the same) to skip it where the official image can be pulled.
#   build    the six images (docker-compose build) with --build-arg BASE_IMAGE; uav-agent's torch from a CPU
#            wheel in $TORCH_WHEEL_DIR (default /opt/wheels) when one is there, else PyTorch's CPU index.
#            Each image's third-party dependencies are a layer of their own, made from the pyproject files alone
#            (docker/deps.py): with docker's layer cache a source change rebuilds only the Skylane packages'
#            --no-deps install and the layers after it. A successful build records what those dependency layers
#            were made of (cache-state) in $STATE_DIR (default /var/cache/skylane-containers, outside any clone).
#   up       the stack with the router this machine can provide: ROUTER=python (default) runs the project's
#            router (python -m skylane.bus.router, compose.pyrouter.yaml) as service zenohd; ROUTER=zenohd the
#            eclipse/zenoh image of compose.yaml. Waits until every service's healthcheck says healthy.
#   episode  one episode through the gateway's API (POST /episodes, follow to completed, metrics, recording).
#   down     docker-compose down -v.
#   cache-state  prints `warm` when the last successful build on this machine had the same dependency inputs
#            (base image id, docker/deps.py, every pyproject.toml and Dockerfile, the torch wheel), else `cold`
#            (.ci/run picks its time limit from it).
# Prints the seconds each phase took; exits non-zero at the first failure, naming it.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
BASE_TAG="${BASE_TAG:-skylane/base:bookworm-py311}"
BASE_IMAGE="${BASE_IMAGE:-$BASE_TAG}"
SUITE="${SUITE:-bookworm}"
MIRROR="${MIRROR:-http://deb.debian.org/debian}"
TORCH_WHEEL_DIR="${TORCH_WHEEL_DIR:-/opt/wheels}"
ROUTER="${ROUTER:-python}"
PROJECT="${PROJECT:-skylane-test}"
STATE_DIR="${STATE_DIR:-/var/cache/skylane-containers}"
free_ports() { # free_ports N: the first of N consecutive free loopback ports
  python3 -c 'import random, socket, sys
n = int(sys.argv[1])
for _ in range(200):
    base = random.randrange(20000, 60000 - n)
    try:
        socks = [socket.create_server(("127.0.0.1", base + i)) for i in range(n)]
    except OSError:
        continue
    [s.close() for s in socks]
    print(base)
    break' "$1"
}
# Host ports of this run (a `skylane up` on this machine may hold 8080 / 9090 / 9876-9879).
API_PORT="${API_PORT:-$(free_ports 1)}"
live="$(free_ports 4)"
export SKYLANE_API_PORT="$API_PORT" SKYLANE_VIEWER_PORT="${SKYLANE_VIEWER_PORT:-$(free_ports 1)}"
export SKYLANE_LIVE_PORTS="${SKYLANE_LIVE_PORTS:-$live-$((live + 3))}"
HEALTH_TIMEOUT_S="${HEALTH_TIMEOUT_S:-300}"
EPISODE_TIMEOUT_S="${EPISODE_TIMEOUT_S:-300}"
TOKEN="${SKYLANE_GATEWAY_AUTH_TOKEN:-containers-$(date +%s)-$$}"
export SKYLANE_GATEWAY_AUTH_TOKEN="$TOKEN"

log() { printf '[test-containers %(%H:%M:%S)T] %s\n' -1 "$*" >&2; }
die() { log "FAILED: $*"; exit 1; }
timed() { # timed NAME CMD...: run, report the seconds
  local name="$1" t0=$SECONDS
  shift
  "$@" || die "$name (after $((SECONDS - t0)) s)"
  log "$name: $((SECONDS - t0)) s"
  echo "$name $((SECONDS - t0))" >>"${TIMES_FILE:-/dev/null}"
}

compose_files() {
  local files=(-f compose.yaml)
  [[ "$ROUTER" == python ]] && files+=(-f compose.pyrouter.yaml)
  [[ -n "${EDGE:-}" ]] && files+=(-f compose.edge.yaml)
  echo "${files[@]}"
}
dc() { # docker-compose with this run's project and files (Compose 1.29 or v2, both read compose.yaml)
  local cmd
  if docker compose version >/dev/null 2>&1; then cmd=(docker compose); else cmd=(docker-compose); fi
  # shellcheck disable=SC2046
  "${cmd[@]}" -p "$PROJECT" $(compose_files) "$@"
}

deps() {
  local missing=()
  command -v dockerd >/dev/null || missing+=(docker.io)
  command -v debootstrap >/dev/null || [[ "$BASE_IMAGE" != "$BASE_TAG" ]] || missing+=(debootstrap)
  docker compose version >/dev/null 2>&1 || command -v docker-compose >/dev/null || missing+=(docker-compose)
  if ((${#missing[@]})); then
    [[ $(id -u) == 0 ]] || die "needs ${missing[*]}: run  sudo apt-get install -y ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "${missing[@]}" >/dev/null
  fi
  if ! docker info >/dev/null 2>&1; then
    [[ $(id -u) == 0 ]] || die "no Docker daemon answers: start one (sudo dockerd &)"
    log "starting dockerd (log /var/log/skylane-dockerd.log)"
    # its own session: a timeout that stops this script's process group (.ci/run) must not stop the daemon
    setsid nohup dockerd >/var/log/skylane-dockerd.log 2>&1 </dev/null &
    for _ in $(seq 60); do docker info >/dev/null 2>&1 && break; sleep 1; done
    docker info >/dev/null 2>&1 || die "dockerd did not come up: see /var/log/skylane-dockerd.log"
  fi
  log "docker $(docker version --format '{{.Server.Version}}') ($(docker info --format '{{.Driver}}')), $(dc version --short 2>/dev/null || dc version | head -1)"
}

base() {
  [[ "$BASE_IMAGE" == "$BASE_TAG" ]] || { log "base: using $BASE_IMAGE as it is"; return 0; }
  if [[ "${REBUILD_BASE:-0}" != 1 ]] && docker image inspect "$BASE_TAG" >/dev/null 2>&1; then
    log "base: $BASE_TAG cached ($(docker image inspect --format '{{.Created}}' "$BASE_TAG"))"
    return 0
  fi
  [[ $(id -u) == 0 ]] || die "debootstrap needs root"
  local rootfs
  rootfs="$(mktemp -d /var/tmp/skylane-base.XXXXXX)"
  log "base: debootstrap $SUITE from $MIRROR into $rootfs"
  debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
    "$SUITE" "$rootfs" "$MIRROR" >"$rootfs.log" 2>&1 || { tail -20 "$rootfs.log" >&2; die "debootstrap"; }
  # The image's python is a virtual environment at /usr/local (as in the official image: python 3.11 as
  # `python`, packages in /usr/local/lib/python3.11/site-packages, scripts in /usr/local/bin, its own pip),
  # so `pip install --prefix=/install` + `COPY /install /usr/local` lands where python looks. Debian's own
  # python would install a prefix under <prefix>/local/... (its posix_local scheme) and refuse (PEP 668).
  chroot "$rootfs" /usr/bin/python3 -m venv /usr/local
  # The package registries are reached with this machine's CA bundle (it may hold a proxy's CA).
  cp /etc/ssl/certs/ca-certificates.crt "$rootfs/etc/ssl/certs/ca-certificates.crt"
  chroot "$rootfs" apt-get clean
  rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/*.bin "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/*
  tar -C "$rootfs" -c . | docker import \
    --change 'ENV PATH=/usr/local/bin:/usr/local/sbin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV LANG=C.UTF-8 SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt PIP_DEFAULT_TIMEOUT=180' \
    --change 'CMD ["python"]' - "$BASE_TAG" >/dev/null
  rm -rf "$rootfs" "$rootfs.log"
  docker run --rm "$BASE_TAG" sh -c 'python -c "import sys; assert sys.version_info[:2] == (3, 11) and sys.prefix == \"/usr/local\"" && pip --version' >&2 ||
    die "the base image has no python 3.11 with pip at /usr/local"
}

torch_wheel() { ls "$TORCH_WHEEL_DIR"/torch-*+cpu-cp311-*.whl 2>/dev/null | head -1 || true; }

deps_key() { # what the images' dependency layers are made of (any change: their pip installs run again)
  {
    docker image inspect --format '{{.Id}}' "$BASE_IMAGE" 2>/dev/null || echo "no base"
    cat docker/deps.py schemas/pyproject.toml libs/*/pyproject.toml services/*/pyproject.toml services/*/Dockerfile
    local wheel
    wheel="$(torch_wheel)"
    [[ -z "$wheel" ]] || stat --format '%n %s %Y' "$wheel"
  } | sha256sum | cut -c1-16
}

cache-state() {
  local key
  key="$(deps_key)"
  if [[ "$(cat "$STATE_DIR/deps-key" 2>/dev/null)" == "$key" ]]; then echo warm; else echo cold; fi
}

build() {
  local torch=()
  local wheel key
  key="$(deps_key)"
  wheel="$(torch_wheel)"
  rm -f docker/wheels/*.whl
  if [[ -n "$wheel" ]]; then
    cp "$wheel" docker/wheels/
    torch=(--build-arg "TORCH_PIP_ARGS=--find-links /wheels")
    log "build: torch from $wheel"
  fi
  # the commit every output of the images carries (skylane.runtime.version); dirty when the tree has changes
  local commit dirty=0
  commit="$(git rev-parse HEAD 2>/dev/null || true)"
  [[ -n "$(git status --porcelain 2>/dev/null)" ]] && dirty=1
  dc build --build-arg "BASE_IMAGE=$BASE_IMAGE" --build-arg "SKYLANE_GIT_COMMIT=$commit" \
    --build-arg "SKYLANE_GIT_DIRTY=$dirty" "${torch[@]}"
  rm -f docker/wheels/*.whl
  mkdir -p "$STATE_DIR" && echo "$key" >"$STATE_DIR/deps-key"
  docker image ls --format '{{.Repository}}:{{.Tag}} {{.Size}}' | grep '^skylane/' >&2
}

SERVICES=(zenohd memory-store channel haps-meta uav-agent sim gateway)

wait_healthy() { # every service of the stack has a container, and every container says healthy
  local deadline=$((SECONDS + HEALTH_TIMEOUT_S)) ids states svc
  while ((SECONDS < deadline)); do
    for svc in "${SERVICES[@]}"; do
      [[ -n "$(dc ps -q "$svc")" ]] || { log "up: service $svc has no container"; dc logs --tail 30 >&2; return 1; }
    done
    ids="$(dc ps -q)"
    # shellcheck disable=SC2086
    states="$(docker inspect --format '{{.Name}} {{.State.Status}} {{if .State.Health}}{{.State.Health.Status}}{{else}}none{{end}}' $ids)"
    if ! grep -qv ' running healthy$' <<<"$states"; then
      log "all $(wc -l <<<"$states") containers healthy"
      echo "$states" | sed 's/^/  /' >&2
      return 0
    fi
    if grep -q ' exited \| dead \| restarting ' <<<"$states"; then echo "$states" >&2; dc logs --tail 30 >&2; return 1; fi
    sleep 3
  done
  echo "$states" >&2
  dc logs --tail 30 >&2
  return 1
}

up() {
  # Compose waits for each dependency's healthcheck (depends_on: service_healthy) and gives up on one that is
  # unhealthy at that moment: that is a failure here, with the logs.
  dc up -d --no-build || { dc ps >&2; dc logs --tail 30 >&2; return 1; }
  wait_healthy
}

episode() {
  local api="http://127.0.0.1:$API_PORT" ep="ctr-$(date +%s)"
  python3 - "$api" "$TOKEN" "$ep" "$EPISODE_TIMEOUT_S" "$(git rev-parse HEAD 2>/dev/null || true)" <<'PY'
import json, sys, time, urllib.error, urllib.request

api, token, ep, timeout_s = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
want_commit = sys.argv[5] or None

def call(method, path, body=None):
    req = urllib.request.Request(api + path, method=method, data=None if body is None else json.dumps(body).encode(),
                                 headers={"Authorization": f"Bearer {token}", "Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as exc:
        sys.exit(f"{method} {path}: HTTP {exc.code}: {exc.read().decode(errors='replace')[:1000]}")

status, body = call("GET", "/health")
health = json.loads(body)
print("health:", json.dumps(health)[:600], file=sys.stderr)
status, body = call("POST", "/episodes", {"scenario": "default", "episode_id": ep,
                                          "overrides": {"n_uavs": 4, "duration_s": 10}})
assert status == 201, (status, body)
t0 = time.monotonic()
while True:
    rec = json.loads(call("GET", f"/episodes/{ep}")[1])
    if rec["state"] not in ("queued", "running"):
        break
    assert time.monotonic() - t0 < timeout_s, f"episode not finished after {timeout_s} s: {rec}"
    time.sleep(1)
assert rec["state"] == "completed", rec
metrics = json.loads(call("GET", f"/episodes/{ep}/metrics")[1])
assert metrics["final"] and metrics["metrics"]["ticks"] == 200, metrics
status, rrd = call("GET", f"/episodes/{ep}/recording")
assert status == 200 and len(rrd) > 10_000, (status, len(rrd))
m = metrics["metrics"]
# the images were built with this checkout's commit (build --build-arg SKYLANE_GIT_COMMIT): their outputs carry it
assert m.get("code_version", {}).get("commit") == want_commit, (m.get("code_version"), want_commit)
print(f"episode {ep}: completed in {time.monotonic() - t0:.1f} s, {m['ticks']} ticks, "
      f"mission_completion {m.get('mission_completion')}, recording {len(rrd)} bytes, "
      f"code_version {m.get('code_version')}", file=sys.stderr)
PY
}

down() { # the test project's containers, networks and volumes; the torch wheel a stopped build left in the context
  dc down -v --remove-orphans >/dev/null 2>&1 || true
  rm -f docker/wheels/*.whl
}

config() { # every compose file and profile through the compose config command
  local llm=() edge
  dc config -q
  ROUTER=zenohd dc config -q
  ROUTER=zenohd dc --profile llm config -q
  llm=("$(ROUTER=zenohd dc --profile llm config --services | sort | tr '\n' ' ')")
  [[ "${llm[0]}" == *ollama* && "${llm[0]}" == *ollama-pull* ]] || die "profile llm lacks ollama: ${llm[0]}"
  ROUTER=zenohd dc --profile vllm config -q
  llm+=("$(ROUTER=zenohd dc --profile vllm config --services | sort | tr '\n' ' ')")
  [[ "${llm[1]}" == *vllm* && "${llm[1]}" == *vllm-config* ]] || die "profile vllm lacks vllm: ${llm[1]}"
  # the edge/cloud split: the edge host's router dials the central one (none named: it only listens)
  EDGE=1 dc config -q
  edge="$(EDGE=1 SKYLANE_CENTRAL_ROUTER=tcp/central.example:7447 dc config)"
  grep -q 'SKYLANE_ROUTER_CONNECT: tcp/central.example:7447' <<<"$edge" ||
    die "compose.edge.yaml: the router does not dial SKYLANE_CENTRAL_ROUTER"
  log "config: compose.yaml, + compose.pyrouter.yaml, --profile llm (${llm[0]}), --profile vllm, + compose.edge.yaml valid"
}

phase="${1:-all}"
case "$phase" in
deps | config | base | build | up | episode | down) timed "$phase" "$phase" ;;
cache-state) cache-state ;;
all)
  TIMES_FILE="${TIMES_FILE:-$(mktemp /tmp/skylane-containers-times.XXXXXX)}"
  export TIMES_FILE
  t_all=$SECONDS
  timed deps deps
  timed config config
  timed base base
  timed build build
  trap down EXIT
  trap 'log "interrupted: taking the stack down"; down; exit 143' TERM INT
  timed up up
  timed episode episode
  timed down down
  trap - EXIT TERM INT
  log "all: $((SECONDS - t_all)) s (phases: $(tr '\n' ' ' <"$TIMES_FILE"))"
  ;;
*) die "unknown phase $phase (all, deps, config, base, build, up, episode, down, cache-state)" ;;
esac
