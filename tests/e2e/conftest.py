"""tests/e2e: the helpers module beside this file is importable by name (``from llm_helpers import …``)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
