"""`safechem-shield`: a thin command line over the Python API.

Each subcommand lives in its own module listed in `COMMANDS`; a module exposes
`add_parser(subparsers)` which registers the subcommand and sets `func=run(args) -> int`.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from ..errors import SafechemError

#: subcommand modules, in --help order
COMMANDS: list[str] = [
    "safechem_core.cli.plugins_cmd",
    "safechem_core.cli.demos_cmd",
    "safechem_core.cli.rollouts_cmd",
    "safechem_core.cli.calibrate_cmd",
    "safechem_core.cli.evaluate_cmd",
    "safechem_core.cli.compare_cmd",
    "safechem_core.cli.report_cmd",
    "safechem_core.cli.demo_cmd",
    "safechem_core.cli.version_cmd",
    "safechem_core.cli.train_cmd",
    "safechem_core.cli.bridge_cmd",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="safechem-shield",
        description="An uncertainty-aware safety shield for learned manipulation policies.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMANDS:
        try:
            importlib.import_module(module).add_parser(sub)
        except ImportError as exc:  # one broken command must not take the whole CLI down
            name = module.rsplit(".", 1)[-1].removesuffix("_cmd").replace("_", "-")
            broken = sub.add_parser(name, help=f"(unavailable: {exc})")
            broken.set_defaults(func=_unavailable(name, exc))
    return parser


def _unavailable(name: str, exc: ImportError) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        print(f"safechem-shield {name}: unavailable: {exc}", file=sys.stderr)
        return 2

    return run


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status. SDK errors print one paragraph, no traceback."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except SafechemError as exc:
        print(f"safechem-shield {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
