# Skylane: the whole stack in containers.
#
#   docker compose up --build                          rule backends, runs anywhere (no GPU, no model)
#   docker compose --profile llm up --build            adds Ollama (GPU) and switches both tiers to it
#   docker compose --profile vllm up --build           adds vLLM (GPU, OpenAI-compatible) instead, for batching at scale
#   docker compose up --scale uav-agent=3              more agent hosts share the UAVs of an episode
#
# Every service starts exactly as the local launcher starts it (`python -m skylane.<service>`) and joins
# the bus in Zenoh client mode through the zenohd router (UDP multicast does not cross Docker networks).
# The gateway publishes the REST API, the Rerun web viewer and one live-view gRPC port per concurrent
# episode on 127.0.0.1 only; set SKYLANE_BIND=0.0.0.0 to expose them (host ports: SKYLANE_API_PORT,
# SKYLANE_VIEWER_PORT, SKYLANE_LIVE_PORTS). tests/compose checks this file against the launcher, the services'
# settings and the Dockerfiles. Multi-host: docs/deploy.md.
#
# Valid for Compose v2 and for Debian's Compose 1.29 (`docker-compose`), which refuses a top-level `name`:
# the project is named by `-p skylane` (or COMPOSE_PROJECT_NAME), else after the directory. No eclipse/zenoh
# image: add `-f compose.pyrouter.yaml` (the project's router). Base image and torch source are build
# arguments of the Dockerfiles (BASE_IMAGE, TORCH_PIP_ARGS); scripts/test-containers.sh builds and runs it all.

x-bus: &bus
  SKYLANE_BUS_MODE: client
  SKYLANE_BUS_CONNECT: '["tcp/zenohd:7447"]'
  SKYLANE_LOG_LEVEL: ${SKYLANE_LOG_LEVEL:-INFO}

x-service: &service
  restart: unless-stopped
  stop_grace_period: 5s
  depends_on:
    zenohd:
      condition: service_healthy

# Health over the bus: the service's own HealthReport (instance = <container hostname>-<pid>) must say ok,
# and its liveliness token must be up (declared last, once the service answers everything: a report alone
# can come from a service still compiling its kernels, and an episode started then found no channel).
x-bus-healthcheck: &bus-healthcheck
  test:
    - CMD-SHELL
    - >-
      skylane status --connect tcp/zenohd:7447 --json | python -c "import json,socket,sys;
      h=socket.gethostname()+'-'; sys.exit(0 if any(r['instance'].startswith(h) and r['status']=='ok'
      and r['alive'] for r in json.load(sys.stdin)) else 1)"
  # One check is a CLI start (~2.5 s at load 10 on 2 cores) plus 2.5 s of waiting for replies; 8 s was exceeded
  # at load 12 (six containers checking at once), which marked a running stack unhealthy and made Compose 1.29
  # refuse to start the gateway. Slow is not unhealthy: 30 s per check, 60 s to start (imports, numba caches).
  interval: 10s
  timeout: 30s
  retries: 3
  start_period: 60s

services:
  zenohd:
    image: eclipse/zenoh:1.10.2 # the router matching eclipse-zenoh 1.10.x in the services
    restart: unless-stopped
    command: ["-l", "tcp/0.0.0.0:7447", "--no-multicast-scouting", "--rest-http-port", "8000"]
    healthcheck:
      test: ["CMD-SHELL", "wget -q -O /dev/null 'http://127.0.0.1:8000/@/*/router' || exit 1"]
      interval: 5s
      timeout: 3s
      retries: 10

  memory-store:
    <<: *service
    build: { context: ., dockerfile: services/memory-store/Dockerfile }
    image: skylane/memory-store:0.1.0
    command: ["python", "-m", "skylane.memory_store"]
    environment:
      <<: *bus
      SKYLANE_MEMORY_STORE_DB_PATH: /data/memory.sqlite3
    volumes:
      - memory:/data
    healthcheck: *bus-healthcheck

  channel:
    <<: *service
    build: { context: ., dockerfile: services/channel/Dockerfile }
    image: skylane/channel:0.1.0
    command: ["python", "-m", "skylane.channel"]
    environment:
      <<: *bus
    healthcheck: *bus-healthcheck

  haps-meta:
    <<: *service
    build: { context: ., dockerfile: services/haps-meta/Dockerfile }
    image: skylane/haps-meta:0.1.0
    command: ["python", "-m", "skylane.haps_meta"]
    environment:
      <<: *bus
      OLLAMA_HOST: http://ollama:11434 # used only when a scenario picks the ollama backend
    healthcheck: *bus-healthcheck

  uav-agent:
    <<: *service
    build: { context: ., dockerfile: services/uav-agent/Dockerfile }
    image: skylane/uav-agent:0.1.0
    command: ["python", "-m", "skylane.uav_agent"]
    environment:
      <<: *bus
      OLLAMA_HOST: http://ollama:11434
    deploy:
      replicas: ${SKYLANE_UAV_AGENTS:-1} # or: docker compose up --scale uav-agent=N
    healthcheck: *bus-healthcheck

  sim:
    <<: *service
    build: { context: ., dockerfile: services/sim/Dockerfile }
    image: skylane/sim:0.1.0
    command: ["python", "-m", "skylane.sim"]
    environment:
      <<: *bus
      SKYLANE_SIM_RUNS_DIR: /runs
      SKYLANE_SIM_MAX_CONCURRENT_EPISODES: "4"
    volumes:
      - runs:/runs
    healthcheck: *bus-healthcheck

  gateway:
    <<: *service
    build: { context: ., dockerfile: services/gateway/Dockerfile }
    image: skylane/gateway:0.1.0
    command: ["python", "-m", "skylane.gateway"]
    depends_on:
      zenohd:
        condition: service_healthy
      sim:
        condition: service_healthy
    environment:
      <<: *bus
      SKYLANE_GATEWAY_HOST: 0.0.0.0
      SKYLANE_GATEWAY_PORT: "8080"
      SKYLANE_GATEWAY_PUBLIC_HOST: ${SKYLANE_PUBLIC_HOST:-127.0.0.1}
      SKYLANE_GATEWAY_AUTH_TOKEN: ${SKYLANE_GATEWAY_AUTH_TOKEN:-} # empty: generated and logged at start
      SKYLANE_GATEWAY_OPEN_READS: ${SKYLANE_GATEWAY_OPEN_READS:-true}
      SKYLANE_GATEWAY_RUNS_DIR: /runs
      SKYLANE_GATEWAY_REGISTRY_PATH: /runs/registry.sqlite3
      SKYLANE_GATEWAY_MAX_CONCURRENT_EPISODES: "4"
      SKYLANE_GATEWAY_RERUN_BIND_IP: 0.0.0.0
      SKYLANE_GATEWAY_RERUN_GRPC_PORT: "9876"
      SKYLANE_GATEWAY_RERUN_WEB_PORT: "9090"
      SKYLANE_GATEWAY_SCENARIO_DEFAULTS_FILE: /config/llm-overrides.json
    ports:
      - "${SKYLANE_BIND:-127.0.0.1}:${SKYLANE_API_PORT:-8080}:8080" # REST API, /docs
      - "${SKYLANE_BIND:-127.0.0.1}:${SKYLANE_VIEWER_PORT:-9090}:9090" # Rerun web viewer
      - "${SKYLANE_BIND:-127.0.0.1}:${SKYLANE_LIVE_PORTS:-9876-9879}:9876-9879" # live-view gRPC, one per episode
    volumes:
      - runs:/runs
      - llm-config:/config:ro
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8080/health', timeout=25)"]
      interval: 10s
      timeout: 30s
      retries: 3
      start_period: 60s

  # --- profile llm: Ollama on a GPU, both tiers switched to it ------------------------------------------
  # Qwen 3.5 needs Ollama >= 0.17.5 (release notes: 0.17.4 adds Qwen 3.5, 0.17.5 the 0.8B-9B sizes and a
  # repetition fix, 0.17.6 Qwen 3.5 tool calls; older servers answer `pull` with HTTP 412, ollama#14431).
  ollama:
    profiles: [llm]
    image: ollama/ollama:${SKYLANE_OLLAMA_TAG:-0.17.7}
    restart: unless-stopped
    environment:
      OLLAMA_NUM_PARALLEL: "8"
      OLLAMA_KEEP_ALIVE: 30m
    volumes:
      - ollama:/root/.ollama
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: all
              capabilities: [gpu]
    healthcheck:
      test: ["CMD", "ollama", "list"]
      interval: 10s
      timeout: 5s
      retries: 10

  # One-shot: pull the configured edge and HAPS models, then tell the gateway to use them. The gateway
  # merges /config/llm-overrides.json into every scenario it launches; it is written only once both pulls
  # succeeded, and lives on a tmpfs volume, so a stack started without the profile stays on the rule backends.
  ollama-pull:
    profiles: [llm]
    image: ollama/ollama:${SKYLANE_OLLAMA_TAG:-0.17.7}
    restart: "no"
    depends_on:
      ollama:
        condition: service_healthy
    environment:
      OLLAMA_HOST: http://ollama:11434
      SKYLANE_EDGE_MODEL: ${SKYLANE_EDGE_MODEL:-qwen3.5:9b}
      SKYLANE_HAPS_MODEL: ${SKYLANE_HAPS_MODEL:-qwen3.5:122b}
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        ollama pull "$$SKYLANE_EDGE_MODEL" && ollama pull "$$SKYLANE_HAPS_MODEL" &&
        printf '{"agents": {"edge": {"backend": "ollama", "model": "%s"}}, "haps": {"llm": {"backend": "ollama", "model": "%s"}}}'
        "$$SKYLANE_EDGE_MODEL" "$$SKYLANE_HAPS_MODEL" > /config/llm-overrides.json
    volumes:
      - llm-config:/config

  # --- profile vllm: an OpenAI-compatible vLLM server on a GPU, both tiers switched to it ------------------
  # For batching many agents at once (continuous batching, automatic prefix caching: every UAV prompt of v3
  # starts with the same P_stat). One model serves both tiers; a larger HAPS model goes on a second server
  # (haps.llm.base_url). Qwen 3.5 needs vLLM >= 0.17 (0.16 refuses its architectures: runpod-workers/
  # worker-vllm#279). Not combined with the llm profile (both write /config/llm-overrides.json). docs/deploy.md.
  vllm:
    profiles: [vllm]
    image: vllm/vllm-openai:${SKYLANE_VLLM_TAG:-v0.17.1}
    restart: unless-stopped
    entrypoint: ["python3", "-m", "vllm.entrypoints.openai.api_server"]
    command:
      - --model=${SKYLANE_VLLM_MODEL:-Qwen/Qwen3.5-9B}
      - --served-model-name=${SKYLANE_VLLM_SERVED_NAME:-qwen3.5-9b}
      - --port=8000
      - --enable-prefix-caching
      - --max-num-seqs=${SKYLANE_VLLM_MAX_NUM_SEQS:-64}
      - --max-model-len=8192
    environment:
      HF_TOKEN: ${HF_TOKEN:-} # only for gated models
    ipc: host
    volumes:
      - hf-cache:/root/.cache/huggingface
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: all
              capabilities: [gpu]
    healthcheck:
      test: ["CMD", "python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=5)"]
      interval: 15s
      timeout: 8s
      retries: 60 # the first start downloads the weights
      start_period: 120s

  # One-shot: once vLLM answers, tell the gateway to put both tiers on it (prompts v3, compact answers,
  # max_concurrency requests of a tick in flight). Written only when the server is healthy, like ollama-pull's.
  vllm-config:
    profiles: [vllm]
    image: vllm/vllm-openai:${SKYLANE_VLLM_TAG:-v0.17.1}
    restart: "no"
    depends_on:
      vllm:
        condition: service_healthy
    environment:
      SKYLANE_VLLM_SERVED_NAME: ${SKYLANE_VLLM_SERVED_NAME:-qwen3.5-9b}
      SKYLANE_VLLM_CONCURRENCY: ${SKYLANE_VLLM_MAX_NUM_SEQS:-64}
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        printf '{"agents": {"edge": {"backend": "openai", "model": "%s", "base_url": "http://vllm:8000/v1", "prompt_version": "v3", "answer_style": "compact", "max_concurrency": %s}}, "haps": {"llm": {"backend": "openai", "model": "%s", "base_url": "http://vllm:8000/v1", "prompt_version": "v3", "answer_style": "compact"}}}'
        "$$SKYLANE_VLLM_SERVED_NAME" "$$SKYLANE_VLLM_CONCURRENCY" "$$SKYLANE_VLLM_SERVED_NAME" > /config/llm-overrides.json
    volumes:
      - llm-config:/config

volumes:
  runs: {} # episode artifacts (metrics.json, ticks.csv, recording.rrd) and the gateway's registry
  memory: {} # the episodic memory pools (SQLite + FAISS)
  ollama: {} # pulled models
  hf-cache: {} # vLLM's downloaded weights (profile vllm)
  llm-config: # written by ollama-pull; tmpfs so it vanishes with `docker compose down`
    driver_opts:
      type: tmpfs
      device: tmpfs
