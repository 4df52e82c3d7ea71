"""`safechem-shield plugins [--json] [--check]`: every registration, and every plugin that failed;
`safechem-shield plugins show KIND NAME [--json]`: one component's config fields.

``--check`` exits 1 when any row is an error (a plugin that failed to load, an invalid or
conflicting registration, a hook pluggy would never call), so a CI job can gate on it.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..errors import ConfigError
from ..plugins import get_host
from .exit_codes import EXIT_CHECK_FAILED

#: exit status of `plugins --check` when something is broken
CHECK_FAILED = EXIT_CHECK_FAILED


def add_parser(sub: Any) -> None:
    p = sub.add_parser("plugins", help="list registered components and plugin load errors")
    p.add_argument("--json", action="store_true", help="print a JSON list of objects")
    p.add_argument(
        "--check",
        action="store_true",
        help=f"exit {CHECK_FAILED} when any plugin or registration is broken or conflicting",
    )
    p.add_argument("action", nargs="?", choices=["show"], help="show: one component's config")
    p.add_argument("kind", nargs="?", help="with show: simulator, estimator, calibrator, ...")
    p.add_argument("name", nargs="?", help="with show: the registered name")
    p.set_defaults(func=run)


def config_fields(kind: str, name: str) -> list[dict[str, Any]]:
    """A registered component's config fields: name, type, default, description."""
    from pydantic_core import PydanticUndefined

    model = get_host().config_model(kind, name)
    rows = []
    for field, info in model.model_fields.items():
        if info.default_factory is not None:
            default: Any = "(" + getattr(info.default_factory, "__name__", "factory") + ")"
        elif info.default is PydanticUndefined:
            default = "(required)"
        else:
            default = info.default
        ann = info.annotation
        type_name = getattr(ann, "__name__", None) or str(ann).replace("typing.", "")
        rows.append(
            {"field": field, "type": type_name, "default": default,
             "description": info.description or ""}
        )  # fmt: skip
    return rows


def _show(args: argparse.Namespace) -> int:
    if not (args.kind and args.name):
        raise ConfigError("plugins show needs KIND and NAME, e.g. plugins show switcher progress")
    rows = config_fields(args.kind, args.name)
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
        return 0
    print(f"{args.kind} {args.name}: {get_host().config_model(args.kind, args.name).__name__}")
    for r in rows:
        print(f"  {r['field']}: {r['type']} = {r['default']!r}")
        if r["description"]:
            print(f"      {r['description']}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.action == "show":
        return _show(args)
    host = get_host()
    rows = host.plugin_rows()
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        _print_table(rows)
    if not args.check:
        return 0
    problems = [r for r in rows if r["status"] == "error"]
    if problems:
        print(
            f"plugins --check: {len(problems)} problem(s); each row marked error above says "
            "what is wrong and how to fix it",
            file=sys.stderr,
        )
        return CHECK_FAILED
    print("plugins --check: every plugin loaded and every registration is valid", file=sys.stderr)
    return 0


def _print_table(rows: list[dict[str, Any]]) -> None:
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
