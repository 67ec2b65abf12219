"""Export the contract as JSON Schema files, one per message: ``skylane-export-schemas [--check]``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .registry import message_models

DEFAULT_DIR = Path(__file__).resolve().parents[3] / "json"


def render(model: type) -> str:
    schema = model.model_json_schema(mode="validation")
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["$id"] = f"https://skylane.dev/schemas/{model.__name__}.json"
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def expected_files() -> dict[str, str]:
    return {f"{name}.json": render(model) for name, model in message_models().items()}


def stale_files(out_dir: Path = DEFAULT_DIR) -> list[str]:
    """Names of files that are missing, differ from the models, or no longer correspond to a model."""
    want = expected_files()
    have = {p.name for p in out_dir.glob("*.json")} if out_dir.exists() else set()
    bad = [n for n, text in want.items() if not (out_dir / n).exists() or (out_dir / n).read_text() != text]
    bad += sorted(have - set(want))
    return sorted(bad)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=DEFAULT_DIR)
    ap.add_argument("--check", action="store_true", help="exit 1 if the files are stale, write nothing")
    args = ap.parse_args(argv)
    if args.check:
        bad = stale_files(args.out)
        if bad:
            print("stale schema files (run `make schemas`): " + ", ".join(bad), file=sys.stderr)
            return 1
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    want = expected_files()
    for p in args.out.glob("*.json"):
        if p.name not in want:
            p.unlink()
    for name, text in want.items():
        (args.out / name).write_text(text)
    print(f"wrote {len(want)} schema files to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
