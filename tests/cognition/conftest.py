"""Cognition tests: helpers (llm_contexts, ollama_double, llama_server) import by name from this folder."""

import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
