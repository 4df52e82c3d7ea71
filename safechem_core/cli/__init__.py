"""`safechem-shield`: a thin command line over the Python API.

Each subcommand lives in its own module listed in `COMMANDS`; a module exposes
`add_parser(subparsers)` which registers the subcommand and sets `func=run(args) -> int`.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Callable, Sequence

from ..errors import SafechemError
from ..logs import LEVEL_ENV, LEVEL_NAMES
from .common import VOCABULARY, RootHelpFormatter, resolve_aliases, use_help_formatter
from .exit_codes import EXIT_CODES, EXIT_ERROR, EXIT_INTERRUPTED, EXIT_OK
from .logs import command_logging, level_for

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
    "safechem_core.cli.select_cmd",
    "safechem_core.cli.bridge_cmd",
    "safechem_core.cli.export_cmd",
]


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    parser = argparse.ArgumentParser(
        prog="safechem-shield",
        description="An uncertainty-aware safety shield for learned manipulation policies.",
        epilog=EXIT_CODES + "\n" + VOCABULARY,
        formatter_class=RootHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"safechem-shield {__version__}")
    # distinct dests: a subcommand's own --quiet (bridge-listen) must not overwrite these
    parser.add_argument(
        "-q",
        "--quiet",
        dest="log_quiet",
        action="count",
        default=0,
        help="log less: warnings off (-qq: errors off too)",
    )
    parser.add_argument(
        "-v",
        "--verbose",
        dest="log_verbose",
        action="count",
        default=0,
        help="log more: -v info, -vv debug",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMANDS:
        try:
            importlib.import_module(module).add_parser(sub)
        except ImportError as exc:  # one broken command must not take the whole CLI down
            name = module.rsplit(".", 1)[-1].removesuffix("_cmd").replace("_", "-")
            broken = sub.add_parser(name, help=f"(unavailable: {exc})")
            broken.set_defaults(func=_unavailable(name, exc))
    use_help_formatter(sub)  # every subcommand's --help shows its defaults
    return parser


def _unavailable(name: str, exc: ImportError) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        print(f"safechem-shield {name}: unavailable: {exc}", file=sys.stderr)
        return EXIT_ERROR

    return run


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status. SDK errors print one paragraph, no traceback."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_OK
    with command_logging(_log_level(args)):
        try:
            resolve_aliases(args)  # deprecated spellings: warned about, then as the new flag
            return int(args.func(args) or EXIT_OK)
        except SafechemError as exc:
            print(f"safechem-shield {args.command}: error: {exc}", file=sys.stderr)
            return EXIT_ERROR
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED


def _log_level(args: argparse.Namespace) -> int:
    """-q / -v when given, else ``SAFECHEM_LOG_LEVEL`` when set to a level name, else WARNING."""
    if args.log_quiet or args.log_verbose:
        return level_for(args.log_quiet, args.log_verbose)
    name = os.environ.get(LEVEL_ENV, "").strip().upper()
    level: int = getattr(logging, name) if name in LEVEL_NAMES else logging.WARNING
    return level


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
