"""The policy adapters take their settings from their config models, the one source of their
defaults; the keyword form validates into the model."""

from __future__ import annotations

import inspect

import pytest

torch = pytest.importorskip("torch")

from safechem_core.errors import ConfigError  # noqa: E402
from safechem_core.policies import (  # noqa: E402
    PolicyEnsemble,
    PolicyEnsembleConfig,
    SampledPolicy,
    SampledPolicyConfig,
)
from tests.policies import policy_doubles as pd  # noqa: E402


def test_no_settings_are_the_models_defaults() -> None:
    members = [pd.linear_member(i) for i in range(3)]
    assert PolicyEnsemble(members).config == PolicyEnsembleConfig(n_members=3)
    assert SampledPolicy(pd.GaussianPolicy()).config == SampledPolicyConfig()
    for cls in (PolicyEnsemble, SampledPolicy):
        params = inspect.signature(cls.__init__).parameters.values()
        with_defaults = {p.name for p in params if p.default is not inspect.Parameter.empty}
        assert with_defaults == {"config"}, cls


def test_keywords_validate_into_the_model() -> None:
    members = [pd.linear_member(i) for i in range(3)]
    est = PolicyEnsemble(members, policy_id="mine-v1")
    assert est.config == PolicyEnsembleConfig(n_members=3, policy_id="mine-v1")
    # M is the number of policies whatever the config says, as with a config
    assert PolicyEnsemble(members, PolicyEnsembleConfig(n_members=5)).config.n_members == 3
    sampled = SampledPolicy(pd.GaussianPolicy(), n_samples=3, seed=2)
    assert sampled.config == SampledPolicyConfig(n_samples=3, seed=2) and sampled.n_members == 3
    with pytest.raises(ConfigError, match="'n_sample'"):
        SampledPolicy(pd.GaussianPolicy(), n_sample=3)
    with pytest.raises(ConfigError, match="'polcy_id'"):
        PolicyEnsemble(members, polcy_id="x")
    with pytest.raises(ConfigError, match="not a SampledPolicyConfig"):
        SampledPolicy(pd.GaussianPolicy(), 3)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="got a config and the fields"):
        SampledPolicy(pd.GaussianPolicy(), SampledPolicyConfig(), seed=1)
