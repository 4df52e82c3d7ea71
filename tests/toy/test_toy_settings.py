"""The toy doubles take their settings from their config models, the one source of their
defaults (CONVENTIONS: no second list of keyword arguments with defaults of their own)."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import safechem_core
from safechem_core.errors import ConfigError
from safechem_core.schemas import EmptyConfig
from safechem_core.toy import (
    RiskyToyConfig,
    RiskyToyEstimator,
    ToyBackup,
    ToyEstimator,
    ToyEstimatorConfig,
    ToyTaskConfig,
    ToyTaskEnv,
)
from safechem_core.toy.task import TOY_MAX_STEPS

CLASSES = [
    (ToyTaskEnv, ToyTaskConfig),
    (ToyEstimator, ToyEstimatorConfig),
    (RiskyToyEstimator, RiskyToyConfig),
    (ToyBackup, EmptyConfig),
]


@pytest.mark.parametrize(("cls", "model"), CLASSES)
def test_no_settings_are_the_models_defaults(cls: type, model: type) -> None:
    assert cls().config == model()
    params = inspect.signature(cls.__init__).parameters.values()
    with_defaults = {p.name for p in params if p.default is not inspect.Parameter.empty}
    assert with_defaults <= {"config", "spread_fn"}  # no setting has a default of its own


@pytest.mark.parametrize(("cls", "model"), CLASSES[:3])
def test_a_misspelled_or_positional_setting_is_a_config_error(cls: type, model: type) -> None:
    with pytest.raises(ConfigError, match="'n_member'"):
        cls(n_member=3)
    with pytest.raises(ConfigError, match=f"not a {model.__name__}"):
        cls(3)


def test_the_settings_are_read_from_the_model() -> None:
    env = ToyTaskEnv(n_envs=3, seed=0)
    assert (env.n_envs, env.task, env.max_steps) == (3, "toy", TOY_MAX_STEPS)
    assert ToyTaskEnv(max_episode_steps=7).max_steps == 7
    est = ToyEstimator(n_members=3, spread=0.25)
    est.reset(n_envs=2)
    out = est.predict(ToyTaskEnv(n_envs=2, seed=0).reset()[0])
    assert est.n_members == 3 and out.member_actions.shape[0] == 3
    # the constant spread is config.spread: a spread_fn of the same constant gives the same
    same = ToyEstimator(n_members=3, spread_fn=lambda obs, step: np.full(obs.shape[0], 0.25))
    again = same.predict(ToyTaskEnv(n_envs=2, seed=0).reset()[0])
    np.testing.assert_array_equal(out.sigma2, again.sigma2)
    risky = RiskyToyEstimator(n_members=2, risk=0.5)
    assert risky.config.spread == RiskyToyConfig().spread and risky.n_members == 2
    assert risky.estimator_key.endswith("+members=2")


def test_the_registry_builds_them_from_their_models(host: object) -> None:
    env = safechem_core.create("simulator", "toy", n_envs=2, seed=1, task="lift")
    assert isinstance(env, ToyTaskEnv) and env.config == ToyTaskConfig(
        n_envs=2, seed=1, task="lift"
    )
    est = safechem_core.create("estimator", "toy", n_members=3)
    assert isinstance(est, ToyEstimator) and est.config == ToyEstimatorConfig(n_members=3)
    assert isinstance(safechem_core.create("backup", "toy"), ToyBackup)
    risky = safechem_core.create("estimator", "toy-risky", risk=0.1)
    assert risky.config == RiskyToyConfig(risk=0.1)
