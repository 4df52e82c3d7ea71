"""Fixtures of the CLI tests: one small toy demo, run once per test process."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

from safechem_core.cli import main
from tests.cli.cli_helpers import DEMO_FLAGS
from tests.run_helpers import builtins_host, copy_run


@pytest.fixture(scope="session")
def toy_demo_once(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """`demo --sims toy DEMO_FLAGS` run once per test process: its run directory and what it
    printed. Read-only: `toy_demo` is a test's own copy."""
    root = tmp_path_factory.mktemp("toy_demo") / "run"
    printed = io.StringIO()
    with builtins_host(), contextlib.redirect_stdout(printed):
        assert main(["demo", "--sims", "toy", "--out", str(root), *DEMO_FLAGS]) == 0
    return root, printed.getvalue()


@pytest.fixture
def toy_demo(toy_demo_once: tuple[Path, str], tmp_path: Path, host: object) -> tuple[Path, str]:
    """The toy demo's run directory (this test's own copy) and what the demo printed."""
    return copy_run(toy_demo_once[0], tmp_path / "run"), toy_demo_once[1]
