"""Write schemas/*.json from the message types: `python -m zuav.bus.schemas [DIR]`."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from zuav.bus.codec import all_schemas


def render() -> dict[str, str]:
    return {f"{name}.json": json.dumps(schema, indent=2, sort_keys=True) + "\n" for name, schema in all_schemas().items()}


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else Path(__file__).resolve().parents[2] / "schemas"
    out.mkdir(parents=True, exist_ok=True)
    for name, text in render().items():
        (out / name).write_text(text)
    print(f"wrote {len(render())} schemas to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
