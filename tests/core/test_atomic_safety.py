"""Artifact writes that cannot destroy or escape: regular files only, never an input, inside
the intended directory, checked before work, umask modes, stale temporary files removed."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from safechem_core.atomic import (
    atomic_path,
    check_output_file,
    check_writable_dir,
    clean_stale_temps,
    write_json,
)
from safechem_core.errors import ConfigError


def device_node(tmp_path: Path) -> Path:
    """A private character device (a copy of /dev/null: major 1, minor 3), or a FIFO when
    this process may not make devices; never the real /dev/null, which a bug would replace."""
    node = tmp_path / "null"
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except PermissionError:
        os.mkfifo(node)
    return node


def test_device_target_is_refused_and_left_alone(tmp_path: Path) -> None:
    node = device_node(tmp_path)
    before = node.lstat()
    with pytest.raises(ConfigError, match=r"null is (a device|not a regular file).*Fix"):
        write_json(node, {"theta": 1})
    with pytest.raises(ConfigError, match="--out"):
        check_output_file(node)
    after = node.lstat()
    assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode)
    assert after.st_ino == before.st_ino  # not replaced
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null"]  # no temp file left


def test_directory_symlink_and_root_targets_are_refused(tmp_path: Path) -> None:
    (tmp_path / "d").mkdir()
    with pytest.raises(ConfigError, match="is a directory"):
        write_json(tmp_path / "d", {})
    (tmp_path / "real.json").write_text("{}")
    (tmp_path / "link.json").symlink_to(tmp_path / "real.json")
    with pytest.raises(ConfigError, match="is a symlink"):
        write_json(tmp_path / "link.json", {"v": 2})
    assert (tmp_path / "real.json").read_text() == "{}"
    with pytest.raises(ConfigError, match="names a directory, not a file"):
        check_output_file("/")


def test_output_is_never_an_input(tmp_path: Path) -> None:
    src = tmp_path / "data.hdf5"
    src.write_bytes(b"precious")
    os.link(src, tmp_path / "alias.hdf5")
    for spelled in (src, tmp_path / "." / "data.hdf5", tmp_path / "alias.hdf5"):
        with pytest.raises(ConfigError, match=r"is the input file.*destroy the input"):
            check_output_file(spelled, inputs=[src], option="--out")
    assert src.read_bytes() == b"precious"
    assert check_output_file(tmp_path / "new.pt", inputs=[src]) == tmp_path / "new.pt"


def test_root_bound_refuses_symlinked_subdirectory(tmp_path: Path) -> None:
    run, outside = tmp_path / "run", tmp_path / "outside"
    run.mkdir()
    outside.mkdir()
    (run / "evaluation").symlink_to(outside)
    with pytest.raises(ConfigError, match=r"evaluation is a symlink"):
        with atomic_path(run / "evaluation" / "report.json", root=run) as tmp:
            tmp.write_text("x")
    with pytest.raises(ConfigError, match="is outside the directory"):
        check_output_file(tmp_path / "elsewhere.json", root=run)
    assert list(outside.iterdir()) == []


def unwritable_dir(tmp_path: Path) -> Path:
    """A directory this process cannot write: mode 0o555, or /proc for root (which ignores
    modes)."""
    if os.geteuid() == 0:
        return Path("/proc")
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    return d


def test_unwritable_directory_fails_at_the_check(tmp_path: Path) -> None:
    d = unwritable_dir(tmp_path)
    with pytest.raises(ConfigError, match=r"not writable.*nothing was computed.*Fix"):
        check_writable_dir(d)
    with pytest.raises(ConfigError, match="--out"):
        check_output_file(d / "thresholds.json")
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(ConfigError, match="exists and is not a directory"):
        check_output_file(f / "thresholds.json")


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_artifact_mode_honours_the_umask(tmp_path: Path, umask: int) -> None:
    old = os.umask(umask)
    try:
        write_json(tmp_path / "a.json", {})
        with atomic_path(tmp_path / "b.bin") as tmp:
            tmp.write_bytes(b"x")
    finally:
        os.umask(old)
    for name in ("a.json", "b.bin"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~umask, name


def test_stale_temporary_files_are_removed_live_ones_kept(tmp_path: Path) -> None:
    dead = 2**22 + 12345  # above the default pid_max: no such process
    (tmp_path / "sub").mkdir()
    stale = [
        tmp_path / f".report.json.{dead}.0123456789ab.tmp",
        tmp_path / ".m1.hdf5.abcd_123.tmp",  # the old mkstemp naming, no pid
        tmp_path / "sub" / f".cell.json.{dead}.ba9876543210.tmp",
    ]
    live = tmp_path / f".x.json.{os.getpid()}.0123456789ab.tmp"
    keep = [live, tmp_path / "report.json", tmp_path / ".hidden.tmp"]
    for p in stale + keep:
        p.write_text("partial")
    removed = clean_stale_temps(tmp_path, recursive=True)
    assert sorted(removed) == sorted(stale)
    assert all(p.exists() for p in keep) and not any(p.exists() for p in stale)


def test_output_check_removes_only_its_own_dead_temporaries(tmp_path: Path) -> None:
    dead = 2**22 + 99
    own = tmp_path / f".th.json.{dead}.0123456789ab.tmp"
    other = tmp_path / ".th.json.abcd_123.tmp"  # no pid: maybe another program's, kept
    live = tmp_path / f".th.json.{os.getpid()}.0123456789ab.tmp"
    for p in (own, other, live):
        p.write_text("partial")
    check_output_file(tmp_path / "th.json")
    assert not own.exists() and other.exists() and live.exists()
