"""The kit checks the attributes each interface declares (what the Shield and the pipeline read):
one double per attribute, each breaking it and nothing else, matched on the kit's message."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pytest

from safechem_core.errors import ConformanceError
from safechem_core.schemas import EstimatorIdentity
from safechem_core.switching import PeakWindowSwitcher
from safechem_core.testing import (
    ToyBackup,
    ToyEstimator,
    ToyTaskEnv,
    check_backup_controller,
    check_estimator,
    check_simulator,
    check_switcher,
)


class SlotSeededEnv(ToyTaskEnv):
    """Claims seeds_per_env but seeds env i from seed[0] + i: the episode follows the slot."""

    def reset(self, seed: Any = None, mask: np.ndarray | None = None) -> Any:
        if seed is not None and np.ndim(seed) == 1:
            seed = np.asarray(seed)[0] + np.arange(self.n_envs)
        return super().reset(seed=seed, mask=mask)


class NamelessEnv(ToyTaskEnv):
    simulator = None  # type: ignore[assignment]


class TruthyStringEnv(ToyTaskEnv):
    seeds_per_env = "yes"  # type: ignore[assignment]


class ZeroDtEnv(ToyTaskEnv):
    control_dt_s = 0.0


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (SlotSeededEnv, "seeds_per_env is True, but reset\\(seed=\\[11, 12, ...\\]\\)"),
        (NamelessEnv, "simulator is None \\(NoneType\\), not str"),
        (TruthyStringEnv, "seeds_per_env is 'yes' \\(str\\), not bool"),
        (ZeroDtEnv, "control_dt_s is 0.0"),
    ],
)
def test_check_simulator_reads_the_declared_attributes(cls: type, message: str) -> None:
    with pytest.raises(ConformanceError, match=message):
        check_simulator(lambda: cls(n_envs=3, seed=0))


class IntHashEstimator(ToyEstimator):
    estimator_key = 1234  # type: ignore[assignment]


class SevenActionsEstimator(ToyEstimator):
    action_dim = 7


class MismatchedIdentity(ToyEstimator):
    estimator_key = "abc"
    identity = EstimatorIdentity(
        content_hash="def", members=4, n_members_total=4, hidden_reset=10, seq_length=10
    )


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (IntHashEstimator, "estimator_key is 1234 \\(int\\), not str or None"),
        (SevenActionsEstimator, "action_dim is 7. Fix: keep the SDK layout: 8"),
        (MismatchedIdentity, "estimator_key is 'abc' but identity.key\\(\\) is 'def"),
    ],
)
def test_check_estimator_reads_the_declared_attributes(cls: type, message: str) -> None:
    with pytest.raises(ConformanceError, match=message):
        check_estimator(lambda: cls(n_members=4))


class NoRobotBackup(ToyBackup):
    robot = None  # type: ignore[assignment]


def test_check_backup_reads_robot() -> None:
    with pytest.raises(ConformanceError, match="robot is None \\(NoneType\\), not str"):
        check_backup_controller(NoRobotBackup, lambda: ToyTaskEnv(n_envs=2, seed=0))


class ListGrid(PeakWindowSwitcher):
    grid_settings: ClassVar[Any] = ["window", "n_peaks"]


class RepeatedGrid(PeakWindowSwitcher):
    grid_settings: ClassVar[tuple[str, ...]] = ("window", "window")


class StringLatch(PeakWindowSwitcher):
    def __init__(self) -> None:
        super().__init__()
        self.latch: Any = "no"  # truthy: the Shield would read it as latching


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (ListGrid, "grid_settings is \\['window', 'n_peaks'\\]"),
        (RepeatedGrid, "grid_settings is \\('window', 'window'\\)"),
        (StringLatch, "latch is 'no' \\(str\\), not bool"),
    ],
)
def test_check_switcher_reads_the_declared_attributes(cls: type, message: str) -> None:
    with pytest.raises(ConformanceError, match=message):
        check_switcher(cls)
