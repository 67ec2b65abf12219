"""tests/env: the helpers module beside this file is importable by name (``from env_helpers import …``)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
