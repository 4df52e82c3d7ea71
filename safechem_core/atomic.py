"""Artifact writes that cannot destroy or escape: atomic (temporary file, fsync, rename),
regular files only, never an input, inside the intended directory, modes from the umask.

Every artifact goes through `atomic_path`. It refuses to replace anything but a regular file
(``--out /dev/null`` as root would otherwise replace the device node with a file), and with
``root=`` it refuses a target whose directory leaves `root` through a symlink. The temporary
file is created with mode 0o666 minus the umask, like any file the user's tools write
(`tempfile.mkstemp` makes 0o600, which hid every artifact from the user's group), and its
name carries the writer's pid, so `clean_stale_temps` can remove what a killed writer left.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import shutil
import stat
from collections.abc import Iterable, Iterator
from glob import escape as glob_escape
from pathlib import Path
from typing import IO, Any

from .errors import ConfigError

#: ``.<target name>.<pid>.<token>.tmp``; older writers used ``.<name>.<random>.tmp``
_TEMP_RE = re.compile(r"^\.(?P<name>.+?)\.(?:(?P<pid>\d+)\.[0-9a-f]{12}|[a-z0-9_]{8})\.tmp$")


def check_output_file(
    path: str | os.PathLike[str],
    *,
    inputs: Iterable[str | os.PathLike[str]] = (),
    option: str = "--out",
    root: str | os.PathLike[str] | None = None,
) -> Path:
    """Check, before any work, that an artifact can be written at `path`; return it.

    Refuses the filesystem root, an existing target that is not a regular file (a device, a
    directory, a FIFO, a symlink), a target that is one of `inputs` (same file, however
    spelled), a directory outside `root` (when given) and a directory that cannot be
    written (probed by creating a file there, which also catches read-only filesystems and
    holds for root). Creates the missing parent directories.

    Raises:
        ConfigError: naming `option`, the path and the fix.
    """
    target = Path(path)
    if target.name in ("", ".", "..") or str(target) == os.sep:
        raise ConfigError(
            f"{option} {str(path)!r} names a directory, not a file. Fix: give a file path "
            "such as out/thresholds.json."
        )
    _refuse_non_regular(target, option)
    for item in inputs:
        if _same_file(target, Path(item)):
            raise ConfigError(
                f"{option} {str(path)!r} is the input file {str(item)!r}; writing it would "
                "destroy the input. Fix: choose another output path."
            )
    parent = target.parent
    if root is not None:
        check_inside(parent, Path(root), option=option)
    check_writable_dir(parent, option=option)
    _clean_own_temps(target)
    return target


def _clean_own_temps(target: Path) -> None:
    """Remove temporary files of `target` left by dead writers (only ours: the exact name with
    a pid, so another program's files beside it are never touched)."""
    for p in target.parent.glob(f".{glob_escape(target.name)}.*.tmp"):
        m = _TEMP_RE.match(p.name)
        if m and m.group("name") == target.name and m.group("pid") is not None:
            pid = int(m.group("pid"))
            if pid != os.getpid() and not _alive(pid) and p.is_file() and not p.is_symlink():
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()


def check_writable_dir(directory: str | os.PathLike[str], *, option: str = "--out") -> Path:
    """Create `directory` if needed and prove it writable by creating a file in it."""
    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ConfigError(
            f"{option}: {d} exists and is not a directory. Fix: choose another output path."
        ) from None
    except OSError as exc:
        raise ConfigError(
            f"{option}: cannot create the output directory {d} ({exc.strerror}). Fix: choose "
            "a writable location or fix its permissions."
        ) from None
    if not d.is_dir():
        raise ConfigError(f"{option}: {d} is not a directory. Fix: choose another output path.")
    probe = d / f".safechem-probe.{os.getpid()}.{secrets.token_hex(6)}.tmp"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise ConfigError(
            f"{option}: the output directory {d} is not writable ({exc.strerror}); nothing was "
            "computed. Fix: choose a writable directory or fix its permissions."
        ) from None
    os.close(fd)
    probe.unlink()
    return d


def check_inside(path: Path, root: Path, *, option: str = "--out") -> None:
    """Refuse `path` unless it lies inside `root` with no symlinked directory in between."""
    try:
        rel = path.absolute().relative_to(root.absolute())
    except ValueError:
        rel = None
    if rel is not None and ".." not in rel.parts:
        here = root
        for part in rel.parts:
            here = here / part
            if here.is_symlink():
                raise ConfigError(
                    f"{option}: {here} is a symlink (to {os.readlink(here)}); outputs are "
                    f"written only into real directories inside {root}. Fix: replace the link "
                    "by a directory or choose another output location."
                )
    if rel is None or ".." in rel.parts or not path.resolve().is_relative_to(root.resolve()):
        raise ConfigError(
            f"{option}: {path} is outside the directory {root}. Fix: keep outputs inside it."
        )


def _refuse_non_regular(target: Path, option: str) -> None:
    try:
        st = target.lstat()
    except (FileNotFoundError, NotADirectoryError):
        return  # nothing there (a parent that is a file is reported by the directory check)
    except OSError as exc:
        raise ConfigError(f"{option}: cannot inspect {target} ({exc.strerror}).") from None
    if stat.S_ISREG(st.st_mode):
        return
    kind = (
        "a directory"
        if stat.S_ISDIR(st.st_mode)
        else "a symlink"
        if stat.S_ISLNK(st.st_mode)
        else "a device"
        if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
        else "not a regular file"
    )
    raise ConfigError(
        f"{option}: {target} is {kind}; artifacts only ever replace regular files. Fix: "
        "give the path of a new or existing regular file."
    )


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet)
        return a.resolve() == b.resolve()


@contextlib.contextmanager
def atomic_path(
    path: str | os.PathLike[str], *, root: str | os.PathLike[str] | None = None
) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on clean exit fsync it and rename it over `path`.

    For writers that want a filename (h5py, torch.save, numpy.savez). On an exception the
    temporary file is removed and `path` is untouched. Refuses (`ConfigError`) a `path` that
    exists and is not a regular file, and with `root` one outside `root` or behind a symlink.
    """
    target = Path(path)
    _refuse_non_regular(target, "output")
    if root is not None:
        check_inside(target.parent, Path(root), option="output")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = _create_temp(target)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            fh.flush()
            os.fsync(fh.fileno())
        _refuse_non_regular(target, "output")  # it may have appeared while we wrote
        os.replace(tmp, target)
        _fsync_dir(target.parent)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def _create_temp(target: Path) -> Path:
    # O_EXCL with mode 0o666: the kernel applies the umask (no process-wide os.umask dance)
    for _ in range(100):
        tmp = target.parent / f".{target.name}.{os.getpid()}.{secrets.token_hex(6)}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise OSError(f"cannot create a temporary file beside {target}")  # pragma: no cover


def clean_stale_temps(directory: str | os.PathLike[str], *, recursive: bool = False) -> list[Path]:
    """Remove temporary files a killed writer left in `directory`; return them.

    A temporary file whose writer pid is still alive is kept (it may be writing now); one
    without a pid (older writers) or of a dead pid is removed. Call it under the run lock.
    """
    d = Path(directory)
    if not d.is_dir():
        return []
    removed = []
    walker = os.walk(d) if recursive else [(str(d), [], os.listdir(d))]
    for folder, _dirs, files in walker:
        for name in files:
            m = _TEMP_RE.match(name)
            if m is None:
                continue
            pid = m.group("pid")
            if pid is not None and (int(pid) == os.getpid() or _alive(int(pid))):
                continue  # a live writer's (ours included): it may be writing now
            p = Path(folder) / name
            with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                if p.is_file() and not p.is_symlink():
                    p.unlink()
                    removed.append(p)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike[str], mode: str = "w", encoding: str | None = "utf-8"
) -> Iterator[IO[Any]]:
    """Open a temporary file for writing; it replaces `path` only if the block succeeds."""
    if "r" in mode or "a" in mode:
        raise ValueError(f"atomic_open is for writing; mode {mode!r} is not allowed, use 'w'/'wb'")
    with atomic_path(path) as tmp:
        enc = None if "b" in mode else encoding
        with open(tmp, mode, encoding=enc) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a fresh temporary directory beside `path`; on clean exit it replaces `path`.

    For artifacts made of several files (a LeRobot dataset, TensorBoard runs): a reader sees
    the old directory or the new one, never half of one. An existing `path` is moved aside and
    removed after the rename; on an exception the temporary directory is removed and `path` is
    untouched. Refuses (`ConfigError`) a `path` that exists and is not a real directory.
    """
    target = Path(path)
    if target.is_symlink() or (target.exists() and not target.is_dir()):
        raise ConfigError(
            f"output {target}: exists and is not a directory (or is a symlink); it is not "
            "replaced. Fix: choose another output path."
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    token = f"{os.getpid()}.{secrets.token_hex(6)}"
    tmp = target.parent / f".{target.name}.{token}.tmp"
    tmp.mkdir()
    try:
        yield tmp
        old = target.parent / f".{target.name}.{token}.old"
        if target.exists():
            os.replace(target, old)
        os.replace(tmp, target)
        _fsync_dir(target.parent)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_json(path: str | os.PathLike[str], data: Any) -> None:
    """Write `data` as pretty JSON atomically."""
    with atomic_open(path, "w") as fh:
        json.dump(data, fh, indent=2, sort_keys=False)
        fh.write("\n")


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write `text` atomically."""
    with atomic_open(path, "w") as fh:
        fh.write(text)


def _fsync_dir(directory: Path) -> None:
    # the rename is only durable once the directory entry is on disk (POSIX); not on Windows
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
