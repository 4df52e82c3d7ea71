"""Regenerate spec/schemas/*.json from the pydantic models (run after changing a model)."""

from __future__ import annotations

import sys
from pathlib import Path

from safechem_core.schema_export import write_all

if __name__ == "__main__":
    root = Path(__file__).resolve().parent.parent
    for path in write_all(root / "spec" / "schemas"):
        print(path.relative_to(root))
    sys.exit(0)
