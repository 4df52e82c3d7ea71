"""Nothing lost: a run killed at any moment leaves readable artifacts and resumes the same."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

from safechem_core.cli import main

DEMO_ARGS = ["demo", "--sim", "toy", "--no-progress"]
DEMO = [sys.executable, "-m", "safechem_core.cli", *DEMO_ARGS]


def _check_artifacts(run: Path) -> None:
    for p in run.rglob("*"):
        if not p.is_file() or p.name.startswith("."):
            continue  # a killed writer may leave its hidden temporary file, never the target
        if p.suffix == ".json":
            json.loads(p.read_text())  # complete, parseable
        elif p.suffix == ".hdf5":
            with h5py.File(p, "r") as fh:
                assert "data" in fh


@pytest.mark.slow
def test_killed_demo_leaves_intact_artifacts_and_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ref = tmp_path / "ref"  # the uninterrupted run: in this process (it is never killed)
    assert main([*DEMO_ARGS, "--out", str(ref)]) == 0
    capsys.readouterr()
    run = tmp_path / "run"
    for delay in (1.0, 2.5, 4.0):
        proc = subprocess.Popen(
            [*DEMO, "--out", str(run)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        time.sleep(delay)  # kill it somewhere in the middle (where depends on the machine)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
        if run.exists():
            _check_artifacts(run)
    subprocess.run([*DEMO, "--out", str(run)], check=True, capture_output=True, timeout=600)
    _check_artifacts(run)
    got = json.loads((run / "evaluation" / "report.json").read_text())
    want = json.loads((ref / "evaluation" / "report.json").read_text())
    assert got == want
