"""A run directory session: checked before work, locked, symlinks out refused, temps cleaned."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from safechem_core.errors import ConfigError
from safechem_core.pipeline.run_dir import RunDir


def test_filesystem_root_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"is the filesystem root.*Fix: --out runs/NAME"):
        RunDir("/").check()


def test_foreign_non_empty_directory_is_refused(tmp_path: Path) -> None:
    (tmp_path / "thesis.tex").write_text("years of work")
    with pytest.raises(ConfigError, match=r"not a run directory.*thesis.tex.*new or empty"):
        RunDir(tmp_path).check()
    RunDir(tmp_path / "new").check()  # a new directory is made
    assert (tmp_path / "new").is_dir()


def test_symlinked_subdirectory_out_of_the_run_is_refused(tmp_path: Path) -> None:
    run = RunDir(tmp_path / "run")
    run.check()
    (tmp_path / "elsewhere").mkdir()
    (run.root / "evaluation").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(ConfigError, match=r"evaluation is a symlink to .*elsewhere.*outside"):
        with run.session():
            pass
    with pytest.raises(ConfigError, match="resolves outside the run directory"):
        _ = run.evaluation
    assert list((tmp_path / "elsewhere").iterdir()) == []


def test_two_sessions_on_one_directory_do_not_interleave(tmp_path: Path) -> None:
    run = RunDir(tmp_path / "run")
    with run.session():
        with pytest.raises(ConfigError, match=rf"in use by another .*pid {os.getpid()}"):
            with RunDir(tmp_path / "run").session():
                pass
        # another process too
        code = (
            "from safechem_core.pipeline.run_dir import RunDir\n"
            f"with RunDir({str(run.root)!r}).session(): pass\n"
        )
        other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert other.returncode != 0 and "is in use by another" in other.stderr
    with run.session():  # released
        pass


def test_session_cleans_stale_temporaries(tmp_path: Path) -> None:
    run = RunDir(tmp_path / "run")
    run.check()
    (run.root / "rollouts").mkdir()
    stale = run.root / "rollouts" / f".m5.hdf5.{2**22 + 7}.0123456789ab.tmp"  # dead writer
    stale.write_bytes(b"half")
    with run.session():
        assert not stale.exists()


def test_unwritable_run_directory_fails_before_work(tmp_path: Path) -> None:
    target = Path("/proc/safechem-run") if os.geteuid() == 0 else tmp_path / "ro" / "run"
    if os.geteuid() != 0:
        (tmp_path / "ro").mkdir(mode=0o555)
    with pytest.raises(ConfigError, match=r"run directory: cannot create|not writable"):
        RunDir(target).check()
