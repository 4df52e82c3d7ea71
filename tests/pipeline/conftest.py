"""Shared settings of the pipeline tests: a small toy sweep."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from safechem_core.pipeline.config import PipelineConfig


def _small_config(**executor: Any) -> PipelineConfig:
    return PipelineConfig.model_validate(
        {
            "rollouts": {"n_episodes": 40, "n_envs": 8},
            "grid": {"windows": [10], "n_peaks": [2, 4, 8]},
            "evaluation": {
                "sizes": [1, 4],
                "thresholds": ["none", 0.9, 0.99],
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
