"""Shared settings of the pipeline tests: a small toy sweep."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.run_dir import RunDir
from safechem_core.pipeline.stages import stage_calibrate, stage_rollouts


def _small_config(**executor: Any) -> PipelineConfig:
    return PipelineConfig.model_validate(
        {
            "rollouts": {"n_episodes": 40, "n_envs": 8},
            "grid": {"windows": [10], "n_peaks": [2, 4, 8]},
            "evaluation": {
                "sizes": [1, 4],
                "quantiles": ["none", 0.9, 0.99],
                "n_groups": 2,
                "episodes_per_group": 8,
                "n_envs": 4,
                "n_traces": 1,
            },
            "executor": executor or {"workers": 0},
        }
    )


@pytest.fixture
def small_config() -> Callable[..., PipelineConfig]:
    """`small_config(**executor)`: 40 rollouts, grid w=10 x n_peaks {2,4,8}, sizes {1,4}."""
    return _small_config


@pytest.fixture
def calibrated(tmp_path, host, small_config) -> tuple[RunDir, PipelineConfig]:
    """A toy run of `small_config` with its rollouts and thresholds."""
    run = RunDir(tmp_path / "run")
    cfg = small_config()
    run.write_config(cfg)
    stage_rollouts(run, cfg)
    stage_calibrate(run, cfg)
    return run, cfg
