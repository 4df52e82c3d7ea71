"""Faults at run time in the episode loop: recorded, never a crash, the other episodes go on."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from safechem_core.errors import SimulationError
from safechem_core.pipeline.runner import BackupPolicy, run_episodes
from safechem_core.testing.doubles import ToyBackup, ToyTaskEnv


class FlakyEnv(ToyTaskEnv):
    """Raises from step() at chosen global step counts (a diverging physics engine)."""

    def __init__(self, n_envs: int, fail_at: set[int], fail_resets: bool = False) -> None:
        super().__init__(n_envs=n_envs, seed=0)
        self.fail_at, self.fail_resets = fail_at, fail_resets
        self.calls = 0

    def step(self, action: np.ndarray) -> Any:
        self.calls += 1
        if self.calls in self.fail_at:
            raise FloatingPointError("simulation unstable: qacc is NaN")
        return super().step(action)

    def reset(self, seed: Any = None, mask: np.ndarray | None = None) -> Any:
        if self.fail_resets and self.calls in self.fail_at:
            raise RuntimeError("cannot reset either")
        return super().reset(seed=seed, mask=mask)


@pytest.mark.parametrize("record", [False, True])
def test_a_simulator_that_raises_mid_episode_faults_only_the_running_episodes(
    record: bool,
) -> None:
    seeds = list(range(10))
    clean = run_episodes(
        ToyTaskEnv(n_envs=3, seed=0), BackupPolicy(ToyBackup()), seeds, record=record
    )
    env = FlakyEnv(3, fail_at={20})
    got = run_episodes(env, BackupPolicy(ToyBackup()), seeds, record=record)
    assert [r.seed for r in got] == seeds  # every episode is accounted for, in order
    faulted = [r for r in got if r.fault is not None]
    assert [r.seed for r in faulted] == [0, 1, 2]  # the three running at step 20
    for r in faulted:
        assert not r.success and r.violation_kind is None and r.length == 19
        assert "simulator raised FloatingPointError: simulation unstable" in r.fault
        if record:  # the data up to the fault is kept
            assert r.obs is not None and r.obs.shape == (19, 29)
            assert r.actions is not None and r.actions.shape == (19, 8)
    # the others ran as if nothing had happened
    assert all(r.success for r in got[3:])
    assert [r.length for r in got[3:]] == [r.length for r in clean[3:]]


def test_a_failing_reset_after_the_fault_ends_the_run_with_both_causes() -> None:
    env = FlakyEnv(2, fail_at={5}, fail_resets=True)
    with pytest.raises(SimulationError, match=r"simulator raised .*resetting the envs .* failed"):
        run_episodes(env, BackupPolicy(ToyBackup()), [0, 1, 2])
