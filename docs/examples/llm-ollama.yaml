# Both tiers on an Ollama server: copy this file, set the models and the URL, then
#   ollama pull qwen3.5:9b && ollama pull qwen3.5:122b
#   skylane episode run docs/examples/llm-ollama.yaml
# or keep a shipped scenario and switch one tier from the command line:
#   skylane episode run default --set agents.edge.backend=ollama --set agents.edge.model=qwen3.5:9b
# Every field is LlmConfig's (schemas/src/skylane/schemas/agent_config.py; docs/llm.md).
name: llm-ollama
description: "M = 10, 60 s, lockstep; edge and HAPS tiers on Ollama (official client, JSON-schema output)."
n_uavs: 10
seed: 7
duration_s: 60
mode: lockstep
sim:
  traffic: mixed
agents:
  edge:                       # the UAV tier: one directive per UAV every second
    backend: ollama
    model: qwen3.5:9b
    base_url: http://127.0.0.1:11434   # omit to use $OLLAMA_HOST (default http://127.0.0.1:11434)
    ollama_api: generate      # /api/generate enforces the answer's schema (docs/llm.md)
    timeout_s: 30             # per request, seconds; a late answer is retried once, then the rule decision
    max_concurrency: 8        # UAV requests of one LLM tick in flight at once (match OLLAMA_NUM_PARALLEL)
  llm_decision_deadline_s: 120  # lockstep: how long an LLM tick may take, seconds
haps:
  llm:                        # the HAPS meta-controller: one directive every 5 s
    backend: ollama
    model: qwen3.5:122b
    base_url: http://127.0.0.1:11434
    timeout_s: 60
