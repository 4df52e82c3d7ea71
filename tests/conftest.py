"""Shared fixtures: plugin hosts with entry-point loading off, registered plugins cleaned up."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from safechem_core.plugins import PluginHost, set_host


@pytest.fixture
def host() -> Iterator[PluginHost]:
    """A process-wide host with only the core's builtins (no entry points), restored after."""
    h = PluginHost(entrypoints=False, builtins=True)
    previous = set_host(h)
    try:
        yield h
    finally:
        set_host(previous)
