"""Renamed and moved public names keep working under their old name.

`run_episodes`' policies: ``act(obs, state)`` is now ``step(obs, state)`` (`act` is the backup
controller's, ``act(state, obs, mask)``, the other way round); the old name warns
(`DeprecationWarning`). `safechem_core.schemas` was split into `schemas`, `thresholds` and
`schema_base`; every name it had is still importable from it.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest

from safechem_core import schema_base, schemas, thresholds
from safechem_core.pipeline.runner import BackupPolicy, EpisodeResult, StepOut, run_episodes
from safechem_core.testing.doubles import ToyBackup, ToyTaskEnv

SEEDS = [0, 1, 2, 3]


def _outcomes(results: list[EpisodeResult]) -> list[tuple[Any, ...]]:
    return [(r.seed, r.success, r.violation_kind, r.length, r.switched) for r in results]


class _OldStylePolicy:
    """A policy of a user's own, written against the old protocol (only `act`)."""

    estimator_s = 0.0

    def __init__(self) -> None:
        self.inner = BackupPolicy(ToyBackup())

    def reset(self, n_envs: Any = None, mask: Any = None, seeds: Any = None) -> None:
        self.inner.reset(n_envs=n_envs, mask=mask, seeds=seeds)

    def act(self, obs: np.ndarray, state: Any) -> StepOut:
        return self.inner.step(obs, state)


class _OverridesAct(BackupPolicy):
    """A subclass that overrides the old name: its override is what runs."""

    calls = 0

    def act(self, obs: np.ndarray, state: Any) -> StepOut:
        type(self).calls += 1
        return super().act(obs, state)


def test_step_runs_without_a_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        run_episodes(ToyTaskEnv(n_envs=2, seed=0), BackupPolicy(ToyBackup()), SEEDS)


def test_the_old_act_of_the_in_tree_policies_warns_and_means_step() -> None:
    env = ToyTaskEnv(n_envs=2, seed=0)
    obs, _ = env.reset(seed=0)
    a, b = BackupPolicy(ToyBackup()), BackupPolicy(ToyBackup())
    a.reset(n_envs=2)
    b.reset(n_envs=2)
    with pytest.warns(DeprecationWarning, match=r"BackupPolicy.act\(obs, state\) is deprecated"):
        old = a.act(obs, env.task_state())
    new = b.step(obs, env.task_state())
    np.testing.assert_array_equal(old.action, new.action)


def test_a_policy_with_only_act_still_runs_with_a_warning() -> None:
    clean = run_episodes(ToyTaskEnv(n_envs=2, seed=0), BackupPolicy(ToyBackup()), SEEDS)
    with pytest.warns(DeprecationWarning, match=r"call step\(obs, state\)"):
        old = run_episodes(ToyTaskEnv(n_envs=2, seed=0), _OldStylePolicy(), SEEDS)  # type: ignore[arg-type]
    assert _outcomes(old) == _outcomes(clean)


def test_a_subclass_overriding_act_keeps_its_override() -> None:
    _OverridesAct.calls = 0
    with pytest.warns(DeprecationWarning):
        got = run_episodes(ToyTaskEnv(n_envs=2, seed=0), _OverridesAct(ToyBackup()), SEEDS)
    assert _OverridesAct.calls > 0
    clean = run_episodes(ToyTaskEnv(n_envs=2, seed=0), BackupPolicy(ToyBackup()), SEEDS)
    assert _outcomes(got) == _outcomes(clean)


#: the public names `safechem_core.schemas` defined before the split
SCHEMAS_NAMES = (
    "Kind KINDS StrictModel EmptyConfig SimulatorConfig SwitcherConfig ProgressSwitcherConfig "
    "SwitcherRef CombinedSwitcherConfig CalibratorConfig ConformalCalibratorConfig "
    "FalseAlarmBound THETA_MAX THETA_RANGE_FACTOR EstimatorIdentity Thresholds Registration "
    "FR3_JOINT_ACC_LIMIT_RAD_S2 EnvelopeConfig DEFAULT_BUDGET_S DEFAULT_BACKUP_BUDGET_S "
    "ShieldConfig load_model validate_model format_validation_error"
).split()


def test_schemas_still_has_every_name_it_had() -> None:
    assert sorted(schemas.__all__) == sorted(SCHEMAS_NAMES)
    for name in SCHEMAS_NAMES:
        assert hasattr(schemas, name), name
    for module in (thresholds, schema_base):
        for name in SCHEMAS_NAMES:
            if hasattr(module, name):
                assert getattr(schemas, name) is getattr(module, name), name
