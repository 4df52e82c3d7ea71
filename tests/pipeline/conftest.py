"""Shared settings of the pipeline tests: a small toy sweep, and its calibrated run made once
per test process (each test gets its own copy)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.run_dir import RunDir
from safechem_core.pipeline.stages import stage_calibrate, stage_evaluate, stage_rollouts
from tests.pipeline.pipeline_helpers import small_pipeline_config
from tests.run_helpers import builtins_host, copy_run


@pytest.fixture
def small_config() -> Callable[..., PipelineConfig]:
    """`small_config(**executor)`: 40 rollouts, grid w=10 x n_peaks {2,4,8}, sizes {1,4}."""
    return small_pipeline_config


@pytest.fixture(scope="session")
def calibrated_once(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The root of a toy run of `small_config` with its rollouts and thresholds, made once per
    test process (seeded: every build is the same run). Read-only: copy it to write."""
    root = tmp_path_factory.mktemp("calibrated") / "run"
    with builtins_host():
        run = RunDir(root)
        cfg = small_pipeline_config()
        run.write_config(cfg)
        stage_rollouts(run, cfg)
        stage_calibrate(run, cfg)
    return root


@pytest.fixture
def calibrated(calibrated_once, tmp_path, host) -> tuple[RunDir, PipelineConfig]:
    """A toy run of `small_config` with its rollouts and thresholds: this test's own copy."""
    return RunDir(copy_run(calibrated_once, tmp_path / "run")), small_pipeline_config()


@pytest.fixture(scope="session")
def evaluated_once(calibrated_once: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`calibrated_once` evaluated too (`stage_evaluate`: cells, report, tables, figures), made
    once per test process. Read-only: copy it to write."""
    root = copy_run(calibrated_once, tmp_path_factory.mktemp("evaluated") / "run")
    with builtins_host():
        stage_evaluate(RunDir(root), small_pipeline_config())
    return root


@pytest.fixture
def evaluated(evaluated_once, tmp_path, host) -> tuple[RunDir, PipelineConfig]:
    """A toy run of `small_config` calibrated and evaluated: this test's own copy."""
    return RunDir(copy_run(evaluated_once, tmp_path / "run")), small_pipeline_config()
