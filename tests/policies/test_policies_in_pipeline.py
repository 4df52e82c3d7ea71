"""The pipeline takes a user's policy by registered name with its config (rollouts stage)."""

from __future__ import annotations

from typing import Any

import pytest

pytest.importorskip("torch")

from safechem_core.pipeline.config import PipelineConfig
from safechem_core.pipeline.rollouts import rollout_shard


def _config(estimator: dict[str, Any], **extra: Any) -> dict[str, Any]:
    cfg = PipelineConfig.model_validate({
        "simulators": ["toy"], "tasks": ["toy"], "max_episode_steps": 15,
        "estimator": estimator, "rollouts": {"n_episodes": 3, "n_envs": 2}, **extra,
    })  # fmt: skip
    return cfg.model_dump(mode="json")


@pytest.mark.parametrize(
    ("estimator", "extra"),
    [
        (
            {
                "name": "policy-ensemble",
                "config": {"factory": "tests.policies.policy_doubles:MlpPolicy"},
            },
            {},
        ),
        (
            {
                "name": "sampled-policy",
                "config": {"factory": "tests.policies.policy_doubles:GaussianPolicy"},
            },
            {"size_field": "n_samples"},  # the pipeline's size guess knows members / n_members
        ),
    ],
)
def test_rollouts_of_a_registered_policy_adapter(estimator: dict, extra: dict) -> None:
    (key, _), episodes = rollout_shard(_config(estimator, **extra), "toy", "toy", 3, [0, 1, 2])
    assert len(episodes) == 3
    assert key is not None and key.endswith("+members=3")  # torch parameters bind thresholds
