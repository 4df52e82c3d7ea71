"""`safechem-shield version`: the SDK's version and those of the engines it can use."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..versions import versions

__all__ = ["add_parser", "run", "versions"]


def add_parser(sub: Any) -> None:
    p = sub.add_parser("version", help="print the SDK and dependency versions")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    v = versions()
    if args.json:
        print(json.dumps(v, indent=2))
    else:
        for k, val in v.items():
            print(f"{k:16s} {val or '(not installed)'}")
    return 0
