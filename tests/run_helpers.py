"""Helpers for tests that share one expensive artefact: a builtins-only plugin host for
fixtures wider than a test, and a private copy of a shared run for a test that writes."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from safechem_core.plugins import PluginHost, set_host


@contextmanager
def builtins_host() -> Iterator[PluginHost]:
    """A process-wide host with only the core's builtins (no entry points), restored after:
    the `host` fixture's host, for a module- or session-scoped fixture."""
    h = PluginHost(entrypoints=False, builtins=True)
    previous = set_host(h)
    try:
        yield h
    finally:
        set_host(previous)


def copy_run(source: Path, dest: Path) -> Path:
    """`source` (a run directory, or any tree) copied to `dest`, modification times kept: the
    run records only paths relative to its root, so the copy is the same run elsewhere."""
    shutil.copytree(source, dest, symlinks=True)
    return dest
