"""Shield your own policy: adapters that turn user policies into an `UncertaintyEstimator`.

* `PolicyEnsemble`: M policies (callables, `torch.nn.Module`s, LeRobot-shaped), stateless or
  recurrent, as one ensemble;
* `SampledPolicy`: ONE stochastic policy sampled K times per step, with a random stream per
  env restarted at each reset;
* either with `action_chunk` set for ACT / diffusion-style policies that return H actions per
  call (`ChunkExecution`: temporal ensembling or receding horizon).

Registered as the estimators ``policy-ensemble`` and ``sampled-policy`` (their configs name a
``module:attribute`` factory that builds the policy). Importing this package does not import
torch; a torch policy brings torch with it.
"""

from __future__ import annotations

from .chunking import ChunkExecutor
from .config import (
    ChunkExecution,
    PolicyCallSettings,
    PolicyEnsembleConfig,
    SampledPolicyConfig,
)
from .estimators import PolicyEnsemble, PolicyEstimator, SampledPolicy, resolve_factory
from .lerobot import build_batch

__all__ = [
    "ChunkExecution",
    "ChunkExecutor",
    "PolicyCallSettings",
    "PolicyEnsemble",
    "PolicyEnsembleConfig",
    "PolicyEstimator",
    "SampledPolicy",
    "SampledPolicyConfig",
    "build_batch",
    "resolve_factory",
]
