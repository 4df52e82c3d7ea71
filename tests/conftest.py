"""Shared fixtures: plugin hosts with entry-point loading off, registered plugins cleaned up."""

from __future__ import annotations

import os

# One thread per test process, set before torch (or numpy's BLAS) is first imported and
# inherited by the CLI subprocesses: `-n auto` already runs a worker per core, and torch's
# default of a thread per core on top of that had two workers' tiny ops spinning against
# each other (a toy evaluation with a 3-member ensemble: 4.9 s with torch's 2 threads beside
# the other worker, 1.2 s with 1). A developer's own OMP_NUM_THREADS is kept.
os.environ.setdefault("OMP_NUM_THREADS", "1")

from collections.abc import Iterator

import pytest
from hypothesis import settings

from safechem_core.pipeline.videos import VIDEOS_ENV
from safechem_core.plugins import PluginHost
from tests.run_helpers import builtins_host

# CI runs the property tests on a fixed sequence of examples (a submission's verdict must not
# depend on which random examples a run drew); a developer's run explores new ones each time
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture
def host() -> Iterator[PluginHost]:
    """A process-wide host with only the core's builtins (no entry points), restored after."""
    with builtins_host() as h:
        yield h


@pytest.fixture(autouse=True)
def _no_report_videos(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """The report's MP4 videos off (`SAFECHEM_REPORT_VIDEOS=0`, inherited by CLI subprocesses)
    for every test but tests/pipeline/test_videos.py, which tests them: replaying and encoding
    them costs seconds per report and no other test looks at them."""
    if request.path.name != "test_videos.py":
        monkeypatch.setenv(VIDEOS_ENV, "0")
