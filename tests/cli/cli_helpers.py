"""`safechem-shield` run in the test's own process: its exit status and what it printed.

Most CLI tests check what a command says and returns, not that it is a separate process, and
a fresh interpreter (with torch, scipy and matplotlib imported again) cost seconds a command.
`main(argv)` is what the console script calls; an exception escaping it is the traceback the
script would have printed, and fails the test with it. The real-process doors (exit statuses,
no traceback, `python -m safechem_core`) are tested as subprocesses in tests/cli/test_doors.py
and tests/cli/test_module_entry.py."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from safechem_core.cli import main

#: a small toy demo (`demo --sims toy DEMO_FLAGS`): 30 calibration rollouts, 2 groups of 6 test
#: episodes, θ0.9; tests/cli/conftest.py runs it once per test process
DEMO_FLAGS = [
    "--rollout-episodes", "30", "--groups", "2", "--episodes", "6", "--n-envs", "4",
    "--quantiles", "none,0.9", "--no-progress",
]  # fmt: skip


@dataclass(frozen=True)
class CliRun:
    """One command's exit status and output (the fields of `subprocess.CompletedProcess`)."""

    returncode: int
    stdout: str
    stderr: str


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> CliRun:
    """`safechem-shield ARGV` in this process; argparse's exits (`SystemExit`) are statuses."""
    capsys.readouterr()  # what the test printed before is not the command's
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse: usage errors (2), --help and --version (0)
        code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    out, err = capsys.readouterr()
    return CliRun(code, out, err)


def cli_in(
    workdir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> Callable[..., CliRun]:
    """`cli(*args)`: `run_cli` with `workdir` as the current directory (for a test's fixture)."""
    monkeypatch.chdir(workdir)
    return lambda *args: run_cli(capsys, *args)
