"""What every command shares: the help formatter, deprecated flag spellings, `--progress` /
`--no-progress` and `--json`.

The vocabulary (the README's CLI section and CHANGELOG.md list it): `--sims` / `--tasks` take
one name or a comma-separated list on every command; counts are `--demos`,
`--rollout-episodes`, `--groups`, `--episodes`; `--config FILE` (JSON or YAML) and dotted
`--set KEY=VALUE` on the commands that run work; `--json` where a tool reads the output.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from typing import Any

from ..errors import ConfigError
from ..logs import LOGGER

log = logging.getLogger(f"{LOGGER}.cli")

#: the top-level --help's summary of the shared flags
VOCABULARY = """\
shared flags: --sims / --tasks take one name or a comma-separated list; --config FILE (JSON or
YAML) and dotted --set KEY=VALUE on the commands that run work; --json prints one JSON document
on stdout; progress bars only on a terminal (--progress forces them, --no-progress drops them).
Old spellings (the command demos, --sim, --task, -n, demo --rollouts, export --task) still
work and warn (CHANGELOG.md).
"""

#: old command name -> new one (argparse aliases of the new one; warned about when used)
DEPRECATED_COMMANDS = {"demos": "collect-demos"}

#: where `DeprecatedAlias` records what it saw, on the parsed namespace
_SEEN = "_deprecated_flags"


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's defaults formatter, without the noise of ``(default: None)`` / ``False``:
    a flag whose default is "not set" says in its help where the value comes from instead."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        default = action.default
        if default is None or default is False or default == [] or action.help is None:
            return action.help
        if isinstance(action, DeprecatedAlias):
            return action.help
        return super()._get_help_string(action)


class RootHelpFormatter(HelpFormatter, argparse.RawDescriptionHelpFormatter):
    """The top-level help: defaults shown, and the exit-status epilog kept as written."""


def use_help_formatter(sub: Any) -> None:
    """Give every subcommand's parser `HelpFormatter` (defaults shown), whoever built it."""
    for parser in sub.choices.values():
        if parser.formatter_class is argparse.HelpFormatter:
            parser.formatter_class = HelpFormatter


class DeprecatedAlias(argparse.Action):
    """An old spelling of a flag: stores into a side attribute and is resolved (with one
    deprecation warning) by `resolve_aliases` once the command's logging is set up.

    Args:
        new: the current spelling, e.g. ``--sims``.
        target: the current flag's dest, e.g. ``sims``.
        new_default: the current flag's default, to tell "given" from "defaulted".
    """

    def __init__(
        self,
        option_strings: Sequence[str],
        dest: str,
        new: str = "",
        target: str = "",
        new_default: Any = None,
        **kwargs: Any,
    ) -> None:
        self.new = new
        self.target = target
        self.new_default = new_default
        kwargs.setdefault("help", f"deprecated spelling of {new}")
        super().__init__(option_strings, f"_alias_{target}", **kwargs)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        seen = list(getattr(namespace, _SEEN, None) or [])
        old = option_string or self.option_strings[0]
        seen.append((old, self.new, self.target, values, self.new_default))
        setattr(namespace, _SEEN, seen)
        setattr(namespace, self.dest, values)


def add_alias(p: argparse.ArgumentParser, old: str, new: str, dest: str, **kwargs: Any) -> None:
    """Register `old` as a deprecated spelling of the flag `new` (whose dest is `dest`)."""
    new_default = p.get_default(dest)
    kwargs.setdefault("metavar", dest.upper())
    p.add_argument(
        old, action=DeprecatedAlias, new=new, target=dest, new_default=new_default, **kwargs
    )


def resolve_aliases(args: argparse.Namespace) -> None:
    """Move each deprecated spelling's value onto its current flag, warning once per flag.

    Raises:
        ConfigError: the old and the new spelling were both given, with different values.
    """
    command = getattr(args, "command", None)
    if command in DEPRECATED_COMMANDS:
        new_name = DEPRECATED_COMMANDS[command]
        log.warning(
            "the command %r is deprecated; use %r (same flags). It still works for now.",
            command,
            new_name,
        )
    for old, new, dest, value, default in getattr(args, _SEEN, None) or []:
        log.warning("%s is deprecated; use %s (same meaning). It still works for now.", old, new)
        current = getattr(args, dest, None)
        if current != default and current != value:
            raise ConfigError(
                f"{old} {value} and {new} {current} disagree. Fix: pass {new} only "
                f"({old} is its deprecated spelling)."
            )
        setattr(args, dest, value)
    if hasattr(args, _SEEN):
        delattr(args, _SEEN)


def names(text: str | None) -> list[str]:
    """``"a, b,"`` -> ``["a", "b"]``: one name or a comma-separated list."""
    return [t.strip() for t in (text or "").split(",") if t.strip()]


def add_progress_flags(p: argparse.ArgumentParser) -> None:
    """``--progress`` / ``--no-progress``: bars on stderr only when it is a terminal, unless
    forced on or off."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--progress",
        dest="progress",
        action="store_const",
        const=True,
        default=None,
        help="progress bars even when stderr is not a terminal (default: only on a terminal)",
    )
    g.add_argument(
        "--no-progress",
        dest="progress",
        action="store_const",
        const=False,
        help="no progress bars",
    )


def show_progress(args: argparse.Namespace) -> bool:
    """Whether to draw progress bars: ``--progress`` / ``--no-progress``, else on a TTY."""
    forced = getattr(args, "progress", None)
    return bool(forced) if forced is not None else sys.stderr.isatty()


def add_json_flag(p: argparse.ArgumentParser, what: str = "the result") -> None:
    p.add_argument(
        "--json",
        action="store_true",
        help=f"print {what} as one JSON object on stdout (messages go to stderr)",
    )


def say_for(args: argparse.Namespace) -> Any:
    """`print` for people; with ``--json``, messages go to stderr so stdout is only JSON."""
    if getattr(args, "json", False):
        return lambda text: print(text, file=sys.stderr)
    return print


def emit_json(record: Any) -> None:
    print(json.dumps(record, indent=2, default=str))


def run_summary(run: Any, report: Any) -> dict[str, Any]:
    """`--json` of the commands that end in an evaluation: where things are, and the report."""
    return {
        "run_dir": str(run.root),
        "complete": report.complete,
        "evaluation": str(run.evaluation),
        "report_html": str(run.report) if run.report.exists() else None,
        "report": report.model_dump(mode="json"),
    }
