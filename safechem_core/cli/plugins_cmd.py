"""`safechem-shield plugins [--json]`: every registration, and every plugin that failed."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..plugins import get_host


def add_parser(sub: Any) -> None:
    p = sub.add_parser("plugins", help="list registered components and plugin load errors")
    p.add_argument("--json", action="store_true", help="print a JSON list of objects")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    rows = get_host().plugin_rows()
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    cols = ("kind", "name", "plugin", "distribution", "version", "status")
    table = [[str(r.get(c) or "-") for c in cols] for r in rows]
    widths = [
        max(len(c), *(len(t[i]) for t in table)) if table else len(c) for i, c in enumerate(cols)
    ]
    print("  ".join(c.upper().ljust(w) for c, w in zip(cols, widths)))
    for r, t in zip(rows, table):
        print("  ".join(v.ljust(w) for v, w in zip(t, widths)))
        if r["status"] == "error":
            print(f"    error: {r['error']}")
            if r.get("hint"):
                print(f"    fix:   {r['hint']}")
    return 0
