"""The pipeline takes the user's own estimator class by "module:attribute", with its config."""

from __future__ import annotations

import pytest

from safechem_core.errors import ConfigError
from safechem_core.pipeline.components import make_estimator, size_field
from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.evaluate import run_sweep
from safechem_core.pipeline.toy import RiskyToyConfig, RiskyToyEstimator


class MyEstimator(RiskyToyEstimator):
    """A user's estimator: any UncertaintyEstimator with a config model."""

    config_model = RiskyToyConfig


class NoModel(RiskyToyEstimator):
    pass


def test_an_estimator_by_import_path_runs_the_sweep(tmp_path, host) -> None:
    cfg = PipelineConfig.model_validate(
        {
            "estimator": {"name": f"{__name__}:MyEstimator", "config": {"risk": 0.5}},
            "evaluation": {"sizes": [1, 3], "quantiles": ["none"], "n_groups": 1,
                           "episodes_per_group": 6, "n_envs": 3, "n_traces": 0},
        }
    )  # fmt: skip
    assert size_field(cfg) == "n_members"
    est = make_estimator(cfg, "toy", "toy", 3)
    assert isinstance(est, MyEstimator) and est.n_members == 3
    report = run_sweep(cfg, {}, tmp_path / "ev", figures=False)
    assert report.complete and {r.size for r in report.rows if r.mode == "ensemble"} == {1, 3}


def test_a_class_without_a_config_model_is_a_clear_error(host) -> None:
    cfg = PipelineConfig.model_validate({"estimator": {"name": f"{__name__}:NoModel"}})
    with pytest.raises(ConfigError, match="config_model"):
        size_field(cfg)


def test_a_sampled_policy_is_sized_by_its_samples(host) -> None:
    cfg = PipelineConfig.model_validate(
        {"estimator": {"name": "sampled-policy", "config": {"factory": "x:y"}}}
    )
    assert size_field(cfg) == "n_samples"
