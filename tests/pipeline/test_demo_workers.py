"""The demo spreads its work over the cores unasked: demonstrations and evaluation cells."""

from __future__ import annotations

import pytest

from safechem_core import workers
from safechem_core.pipeline.demo import DemoSizes, real_config, toy_config
from safechem_core.pipeline.run_dir import RunDir


@pytest.mark.parametrize(("cores", "expected"), [(1, 1), (2, 2), (16, workers.DEFAULT_MAX_WORKERS)])
def test_the_real_demo_runs_its_cells_in_one_worker_a_core(
    tmp_path, monkeypatch: pytest.MonkeyPatch, cores: int, expected: int
) -> None:
    monkeypatch.setattr(workers.os, "cpu_count", lambda: cores)
    assert workers.default_workers() == expected
    cfg = real_config(RunDir(tmp_path / "run"), ["mujoco"], ["lift"], DemoSizes())
    assert cfg.executor.kind == "local" and cfg.executor.workers == expected
    # the toy chain stays in this process: its cells take milliseconds, a worker seconds
    assert toy_config().executor.workers == 0
