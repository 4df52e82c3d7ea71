"""``toy-risky``: a toy ensemble that sometimes fails, with warning signs, for the pipeline.

The builtin ``toy`` estimator always succeeds with a constant spread, which leaves nothing to
calibrate. This one follows the toy expert (`safechem_core.toy.task`) but, in a seeded
share of episodes (`risk`), drops the object after carrying it for `drop_after` steps; its
members start to disagree `warning_steps` before the drop (spread ramps up), so a calibrated
shield can hand over to the toy backup in time. Outside those episodes the spread wanders
(deterministically, from the observation) with occasional short spikes: false alarms exist.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
from pydantic import Field
from pydantic_core import to_json

from ..interfaces import EstimatorOutput
from ..layout import GOAL_POS, GRIPPER, GRIPPER_OPEN_M, OBJECT_POS, TCP_POS
from ..settings import settings_model
from .estimator import ToyEstimator, ToyEstimatorConfig, reset_counts
from .task import CLOSED_BELOW, GRASP_RADIUS


class RiskyToyConfig(ToyEstimatorConfig):
    """Settings of ``toy-risky``: the toy ensemble's (n_members: the first k members, seed:
    their offsets) with a larger base spread, and the risky episodes'."""

    spread: float = Field(2e-3, gt=0.0, description="base disagreement scale (rad)")
    risk: float = Field(0.3, ge=0.0, le=1.0, description="share of risky episodes")
    drop_after: int = Field(10, ge=1, description="transport steps before a risky drop")
    warning_steps: int = Field(10, ge=0, description="steps of rising spread before the drop")


#: what the stand-in content hash covers, in the order it was hashed before RiskyToyConfig
#: extended ToyEstimatorConfig (which moved `seed` first), so that the hash is unchanged
_HASHED = ("spread", "risk", "drop_after", "warning_steps", "seed")


def _stand_in_hash(cfg: RiskyToyConfig) -> str:
    data = cfg.model_dump(exclude={"n_members"})
    ordered = {k: data.pop(k) for k in _HASHED} | data  # a subclass's own fields last
    payload = to_json(ordered)  # pydantic's own serialisation, as model_dump_json wrote it
    return f"toy-risky-{hashlib.sha256(payload).hexdigest()[:32]}"


def _risky(goal: np.ndarray, risk: float) -> np.ndarray:
    """`(n,)` bool: the episode is risky, a pure function of its goal position (seeded)."""
    u = np.modf(np.abs(goal[:, 0] * 7919.0 + goal[:, 1] * 104729.0))[0]
    return u < risk


class RiskyToyEstimator(ToyEstimator):
    """The toy expert plus members' offsets; risky episodes drop the object (see module doc).

    `estimator_key` is a stand-in identity key (seed, settings, +members=k) so that threshold
    binding is exercised exactly as with a real checkpoint.
    """

    config: RiskyToyConfig

    def __init__(self, config: RiskyToyConfig | None = None, **fields: Any) -> None:
        super().__init__(settings_model(RiskyToyConfig, config, fields, type(self).__name__))
        self.estimator_key = f"{_stand_in_hash(self.config)}+members={self.config.n_members}"
        self._carry = np.zeros(0, dtype=np.int64)

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        super().reset(n_envs=n_envs, mask=mask)
        self._carry = reset_counts(self._carry, n_envs, mask)

    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        obs = np.asarray(obs, dtype=np.float64)
        n = obs.shape[0]
        if self._carry.shape[0] != n:
            self.reset(n_envs=n)
        step = self._step.copy()
        c = self.config
        tcp, obj = obs[:, TCP_POS], obs[:, OBJECT_POS]
        holding = (np.linalg.norm(tcp - obj, axis=1) < GRASP_RADIUS) & (
            obs[:, GRIPPER].sum(axis=1) < CLOSED_BELOW
        )
        self._carry = np.where(holding, self._carry + 1, self._carry)
        risky = _risky(obs[:, GOAL_POS], c.risk)
        # a smooth wander (deterministic in the episode's object/goal) plus rare short spikes
        phase = obs[:, GOAL_POS.start] * 97.0 + obs[:, OBJECT_POS.start] * 31.0
        wander = 1.0 + 0.6 * np.sin(0.31 * step + phase) * np.cos(0.07 * step + 2.0 * phase)
        spike = (np.sin(1.7 * step + 5.0 * phase) > 0.97).astype(np.float64) * 2.5
        to_drop = c.drop_after - self._carry
        ramp = np.clip((c.warning_steps - to_drop) / max(c.warning_steps, 1), 0.0, 1.0)
        scale = c.spread * (wander + spike + np.where(risky & holding, 8.0 * ramp, 0.0))
        self._spread = lambda o, s: scale
        out = super().predict(obs)
        action = out.action.copy()
        members = out.member_actions.copy()
        drop = risky & holding & (self._carry >= c.drop_after)
        action[drop, 7] = GRIPPER_OPEN_M
        members[:, drop, 7] = GRIPPER_OPEN_M
        return EstimatorOutput(action=action, sigma2=out.sigma2, member_actions=members)
