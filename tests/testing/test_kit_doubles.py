"""The conformance kit itself: the reference doubles pass, doubles breaking one rule fail."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from safechem_core.errors import ConformanceError
from safechem_core.interfaces import BackupOutput, EstimatorOutput, TaskState
from safechem_core.testing import (
    ToyBackup,
    ToyEstimator,
    ToyTaskEnv,
    check_backup_controller,
    check_estimator,
    check_simulator,
)


def test_reference_doubles_pass() -> None:
    check_simulator(lambda: ToyTaskEnv(n_envs=3, seed=0))
    check_estimator(lambda: ToyEstimator(n_members=4))
    check_backup_controller(ToyBackup, lambda: ToyTaskEnv(n_envs=3, seed=0))


# -- simulators breaking one rule each ------------------------------------------------------


class UnseededEnv(ToyTaskEnv):
    _global = np.random.default_rng()

    def reset(self, seed: int | None = None, mask: np.ndarray | None = None) -> Any:
        _obs, info = super().reset(seed=None, mask=mask)  # ignores the seed
        self._obj[:, 0] = self._global.uniform(0.4, 0.6, self.n_envs)
        return self._obs(), info


class UnclippedEnv(ToyTaskEnv):
    def step(self, action: np.ndarray) -> Any:
        _, *rest = super().step(action)
        self._q = np.asarray(action, dtype=np.float64)[:, :7].copy()  # jumps past the limits
        return (self._obs(), *rest)


class NanTolerantEnv(ToyTaskEnv):
    def step(self, action: np.ndarray) -> Any:
        return super().step(
            np.nan_to_num(np.asarray(action)).reshape(self.n_envs, -1)[:, :8]
            if np.asarray(action).shape[-1] == 8
            else action
        )


class Float32Env(ToyTaskEnv):
    def _obs(self) -> np.ndarray:
        return super()._obs().astype(np.float32)


class ResetAllEnv(ToyTaskEnv):
    def reset(self, seed: int | None = None, mask: np.ndarray | None = None) -> Any:
        return super().reset(seed=seed, mask=None)


class NoKindEnv(ToyTaskEnv):
    def step(self, action: np.ndarray) -> Any:
        obs, r, term, trunc, info = super().step(action)
        info["safety_violation"] = np.ones(self.n_envs, dtype=bool)
        return obs, r, term, trunc, info


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (UnseededEnv, "reset\\(seed=3\\) twice gave different observations"),
        (UnclippedEnv, "joint positions left the limits"),
        (NanTolerantEnv, "a NaN action was accepted"),
        (Float32Env, "dtype is float32"),
        (ResetAllEnv, "changed envs outside the mask"),
        (NoKindEnv, "safety_violation=True but violation_kind=None"),
    ],
)
def test_check_simulator_catches(cls: type[ToyTaskEnv], message: str) -> None:
    with pytest.raises(ConformanceError, match=message):
        check_simulator(lambda: cls(n_envs=3, seed=0))


# -- estimators breaking one rule each ------------------------------------------------------


class StdEstimator(ToyEstimator):
    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        out = super().predict(obs)
        return EstimatorOutput(out.action, np.sqrt(out.sigma2), out.member_actions)


class FirstMemberEstimator(ToyEstimator):
    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        out = super().predict(obs)
        return EstimatorOutput(out.member_actions[0], out.sigma2, out.member_actions)


class StickyEstimator(ToyEstimator):
    """Its output depends on a step counter that reset() forgets to clear."""

    def __init__(self) -> None:
        super().__init__(n_members=4, spread_fn=lambda obs, step: 1e-3 * (1 + step))
        self._forever = 0

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        if n_envs is not None and self._step.shape[0] != n_envs:
            super().reset(n_envs=n_envs)


class NoShapeCheckEstimator(ToyEstimator):
    def predict(self, obs: np.ndarray) -> EstimatorOutput:
        padded = np.zeros((obs.shape[0], 29))
        padded[:, : obs.shape[1]] = obs
        return super().predict(padded)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: StdEstimator(n_members=4), "sigma2 is not the members' variance"),
        (lambda: FirstMemberEstimator(n_members=4), "action is not the mean"),
        (StickyEstimator, "same observations after reset\\(\\) gave different actions"),
        (lambda: NoShapeCheckEstimator(n_members=4), "wrongly shaped observation .* was accepted"),
    ],
)
def test_check_estimator_catches(make: Any, message: str) -> None:
    with pytest.raises(ConformanceError, match=message):
        check_estimator(make)


# -- backups breaking one rule each ---------------------------------------------------------


class WildBackup(ToyBackup):
    def act(
        self, state: TaskState, obs: np.ndarray, mask: np.ndarray | None = None
    ) -> BackupOutput:
        out = super().act(state, obs, mask)
        out.action[:, 7] = 0.5  # gripper wider than it opens
        return out


class SilentBackup(ToyBackup):
    def act(
        self, state: TaskState, obs: np.ndarray, mask: np.ndarray | None = None
    ) -> BackupOutput:
        out = super().act(state, obs, mask)
        return BackupOutput(out.action, [""] * state.n_envs, out.unrecoverable)


@pytest.mark.parametrize(
    ("cls", "message"),
    [(WildBackup, "left the env's action bounds"), (SilentBackup, "report a phase name")],
)
def test_check_backup_catches(cls: type[ToyBackup], message: str) -> None:
    with pytest.raises(ConformanceError, match=message):
        check_backup_controller(cls, lambda: ToyTaskEnv(n_envs=2, seed=0))
