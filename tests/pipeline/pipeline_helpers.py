"""The pipeline tests' small toy sweep, for fixtures and modules alike."""

from __future__ import annotations

from typing import Any

from safechem_core.pipeline.config import PipelineConfig


def small_pipeline_config(**executor: Any) -> PipelineConfig:
    """40 rollouts, grid w=10 x n_peaks {2,4,8}, sizes {1,4}; `executor` its executor settings
    (default: inline, no worker processes)."""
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
