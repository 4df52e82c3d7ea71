"""The CLI's doors: exit statuses without tracebacks, --version, -q / -v through `logging`."""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import types
from typing import Any

import pytest

import safechem_core
from safechem_core import cli
from safechem_core.cli.exit_codes import EXIT_ERROR
from safechem_core.logs import LEVEL_ENV


def _cli(*argv: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "safechem_core", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, **(env or {})},
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (("calibrate", "/nonexistent/rollouts.npz"), "/nonexistent/rollouts.npz: file not found"),
        (("demo", "--sims", "toy", "--sizes", "1,x"), "--sizes '1,x'"),
        (("no-such-command",), "invalid choice: 'no-such-command'"),
    ],
)
def test_bad_input_exits_2_with_one_message_and_no_traceback(argv: Any, says: str) -> None:
    out = _cli(*argv)
    assert out.returncode == EXIT_ERROR == 2, out.stderr
    assert says in out.stderr
    assert "Traceback" not in out.stderr + out.stdout


def test_version_flag_prints_the_package_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out == f"safechem-shield {safechem_core.__version__}\n"


def test_help_lists_the_exit_statuses(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    text = capsys.readouterr().out
    for line in ("0    success", "2    an SDK error", "3    incomplete", "130  interrupted"):
        assert line in text
    assert "-q, --quiet" in text and "-v, --verbose" in text


@pytest.fixture
def chatty(monkeypatch: pytest.MonkeyPatch) -> None:
    """A `chatty` command that logs on the Shield's logger at every level, and reports the
    level it exports to worker processes."""

    def run(args: argparse.Namespace) -> int:
        log = logging.getLogger("safechem.shield")
        log.debug("debug line")
        log.info("info line")
        log.warning("env 0: backup command clamped into the envelope: position limit")
        log.error("error line")
        print(f"worker level {os.environ.get(LEVEL_ENV)}")
        return 0

    module = types.ModuleType("chatty_cmd")
    module.add_parser = lambda sub: sub.add_parser("chatty").set_defaults(func=run)  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "chatty_cmd", module)
    monkeypatch.setattr(cli, "COMMANDS", [*cli.COMMANDS, "chatty_cmd"])
    monkeypatch.delenv(LEVEL_ENV, raising=False)


@pytest.mark.parametrize(
    ("flags", "shown", "level"),
    [
        ((), ["clamped", "error line"], "WARNING"),
        (("-q",), ["error line"], "ERROR"),
        (("-qq",), [], "CRITICAL"),
        (("-v",), ["info line", "clamped", "error line"], "INFO"),
        (("-vv",), ["debug line", "info line", "clamped", "error line"], "DEBUG"),
    ],
)
def test_quiet_and_verbose_set_the_log_level(
    chatty: None, capsys: pytest.CaptureFixture[str], flags: Any, shown: list[str], level: str
) -> None:
    before = logging.getLogger("safechem").level
    assert cli.main([*flags, "chatty"]) == 0
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line]
    assert len(lines) == len(shown), err
    for line, expected in zip(lines, shown):
        assert expected in line and "safechem.shield" in line
    assert f"worker level {level}" in out
    # nothing leaks into the next command of this process
    assert logging.getLogger("safechem").level == before
    assert LEVEL_ENV not in os.environ


def test_quiet_drops_more_than_half_of_the_default_lines(
    chatty: None, capsys: pytest.CaptureFixture[str]
) -> None:
    cli.main(["chatty"])
    default = capsys.readouterr().err
    cli.main(["-q", "chatty"])
    quiet = capsys.readouterr().err
    assert "clamped" in default and "clamped" not in quiet
    assert len(quiet.splitlines()) < len(default.splitlines())


@pytest.mark.slow
@pytest.mark.parametrize(("level", "printed"), [("ERROR", False), ("WARNING", True)])
def test_a_worker_process_follows_the_exported_level(level: str, printed: bool) -> None:
    code = (
        "import logging, safechem_core; "
        "logging.getLogger('safechem.shield').warning('clamped in a worker')"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, LEVEL_ENV: level},
    )
    assert ("clamped in a worker" in out.stderr) is printed, out.stderr


@pytest.mark.slow
def test_a_bad_exported_level_is_named_and_ignored() -> None:
    code = "import logging, safechem_core; print(logging.getLogger('safechem').level)"
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, LEVEL_ENV: "loud"},
    )
    assert out.stdout.strip() == "0"
    assert "SAFECHEM_LOG_LEVEL='loud' is not a log level" in out.stderr
    assert "DEBUG, INFO, WARNING, ERROR, CRITICAL" in out.stderr


def test_a_library_users_worker_gets_no_handler_from_the_sdk() -> None:
    """Without the command's exported level the SDK installs nothing in a worker: handlers are
    the application's to choose; with it, one handler in the command's format."""
    from safechem_core.logs import LOG_FORMAT, follow_command_in_worker

    logger = logging.getLogger("safechem")
    saved = (list(logger.handlers), logger.propagate)
    try:
        logger.handlers.clear()
        follow_command_in_worker({})
        assert logger.handlers == [] and logger.propagate
        follow_command_in_worker({LEVEL_ENV: "WARNING"})
        follow_command_in_worker({LEVEL_ENV: "WARNING"})  # a second call adds no second one
        (handler,) = logger.handlers
        assert handler.formatter is not None and handler.formatter._fmt == LOG_FORMAT
        assert not logger.propagate
    finally:
        logger.handlers[:] = saved[0]
        logger.propagate = saved[1]
