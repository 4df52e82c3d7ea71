"""The toy ensemble: the toy expert plus fixed per-member offsets (registered as ``toy``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from ..interfaces import EstimatorOutput, UncertaintyEstimator
from ..layout import ACTION_DIM, OBS_DIM
from ..schemas import StrictModel
from ..settings import settings_model
from ..uncertainty import ensemble_variance
from .task import toy_expert

SpreadFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


class ToyEstimatorConfig(StrictModel):
    """Settings of the toy ensemble (a reference double, no learning)."""

    size_field: ClassVar[str] = "n_members"

    n_members: int = Field(5, ge=1, le=64, description="ensemble size M")
    spread: float = Field(1e-3, ge=0.0, description="members' disagreement scale (rad)")
    seed: int = Field(0, ge=0, description="seeds the members' offsets")


def reset_counts(counts: np.ndarray, n_envs: int | None, mask: np.ndarray | None) -> np.ndarray:
    """Per-env step counters after `reset(n_envs, mask)`: new zeros for `n_envs`, else zero
    the envs in `mask` (all when None), in place."""
    if n_envs is not None:
        return np.zeros(n_envs, dtype=np.int64)
    counts[slice(None) if mask is None else np.asarray(mask, dtype=bool)] = 0
    return counts


class ToyEstimator(UncertaintyEstimator):
    """A fake ensemble: the toy expert plus a per-member offset scaled by `spread(obs, step)`.

    Args:
        config: the settings (`ToyEstimatorConfig`: n_members, spread, seed; None: validated
            from `fields`, the model's defaults for the rest).
        spread_fn: callable `(obs (n, 29), step (n,)) -> (n,)` scale of the members'
            disagreement (rad), a behaviour rather than a setting; None: the constant
            ``config.spread``.
        **fields: the settings by name, e.g. ``n_members=3``.
    """

    def __init__(
        self,
        config: ToyEstimatorConfig | None = None,
        *,
        spread_fn: SpreadFn | None = None,
        **fields: Any,
    ) -> None:
        self.config: ToyEstimatorConfig = settings_model(
            ToyEstimatorConfig, config, fields, type(self).__name__
        )
        self.n_members = self.config.n_members
        spread = self.config.spread
        self._spread: SpreadFn = spread_fn or (lambda obs, step: np.full(obs.shape[0], spread))
        offsets = np.random.default_rng(self.config.seed).standard_normal(
            (self.n_members, ACTION_DIM)
        )
        offsets[:, 7] = 0.0  # the gripper channel is not perturbed
        self._offsets = offsets - offsets.mean(axis=0)  # the mean action stays the expert's
        self._step = np.zeros(0, dtype=np.int64)

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        self._step = reset_counts(self._step, n_envs, mask)

    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != OBS_DIM:
            raise ValueError(f"obs has shape {obs.shape}, expected (n_envs, {OBS_DIM})")
        if self._step.shape[0] != obs.shape[0]:
            self.reset(n_envs=obs.shape[0])
        expert, _ = toy_expert(obs)
        scale = np.asarray(self._spread(obs, self._step.copy()), dtype=np.float64)
        members = expert[None] + self._offsets[:, None, :] * scale[None, :, None]
        self._step += 1
        return EstimatorOutput(
            action=members.mean(axis=0), sigma2=ensemble_variance(members), member_actions=members
        )
