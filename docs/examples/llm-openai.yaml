# Both tiers on an OpenAI-compatible server (vLLM, SGLang, llama.cpp server, Ollama's /v1): copy this file,
# set the models and the URL, put the key (if the server wants one) in the variable named by api_key_env, then
#   export SKYLANE_LLM_API_KEY=...
#   skylane episode run docs/examples/llm-openai.yaml
# or switch one tier of a shipped scenario from the command line:
#   skylane episode run default --set agents.edge.backend=openai --set agents.edge.base_url=http://127.0.0.1:8000/v1
# Every field is LlmConfig's (schemas/src/skylane/schemas/agent_config.py; docs/llm.md).
name: llm-openai
description: "M = 10, 60 s, lockstep; edge and HAPS tiers on an OpenAI-compatible server (/v1/chat/completions)."
n_uavs: 10
seed: 7
duration_s: 60
mode: lockstep
sim:
  traffic: mixed
agents:
  edge:
    backend: openai
    model: Qwen/Qwen3.5-9B            # the name the server lists under /v1/models
    base_url: http://127.0.0.1:8000/v1
    api_key_env: SKYLANE_LLM_API_KEY  # sent as a Bearer token when set
    openai_response_format: json_schema  # vLLM, SGLang, Ollama /v1; llama.cpp server: json_object
    timeout_s: 30
    max_concurrency: 8
  llm_decision_deadline_s: 120
haps:
  llm:
    backend: openai
    model: Qwen/Qwen3.5-122B
    base_url: http://127.0.0.1:8001/v1   # another server, or the same one
    api_key_env: SKYLANE_LLM_API_KEY
    openai_response_format: json_schema
    timeout_s: 60
