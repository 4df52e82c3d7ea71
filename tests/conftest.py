"""Shared fixtures: plugin hosts with entry-point loading off, registered plugins cleaned up."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
from hypothesis import settings

from safechem_core.pipeline.videos import VIDEOS_ENV
from safechem_core.plugins import PluginHost, set_host

# CI runs the property tests on a fixed sequence of examples (a submission's verdict must not
# depend on which random examples a run drew); a developer's run explores new ones each time
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture
def host() -> Iterator[PluginHost]:
    """A process-wide host with only the core's builtins (no entry points), restored after."""
    h = PluginHost(entrypoints=False, builtins=True)
    previous = set_host(h)
    try:
        yield h
    finally:
        set_host(previous)


@pytest.fixture(autouse=True)
def _no_report_videos(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """The report's MP4 videos off (`SAFECHEM_REPORT_VIDEOS=0`, inherited by CLI subprocesses)
    for every test but tests/pipeline/test_videos.py, which tests them: replaying and encoding
    them costs seconds per report and no other test looks at them."""
    if request.path.name != "test_videos.py":
        monkeypatch.setenv(VIDEOS_ENV, "0")
