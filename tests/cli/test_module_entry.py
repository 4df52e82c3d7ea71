"""`python -m safechem_core` is the CLI."""

from __future__ import annotations

import subprocess
import sys


def test_python_m_safechem_core_runs_the_cli() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "safechem_core", "plugins", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout and "plugins" in out.stdout
