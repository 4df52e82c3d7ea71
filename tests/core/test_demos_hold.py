"""Demos collection with ``hold_steps``: the same episodes, recorded past the first success."""

from __future__ import annotations

import numpy as np
import pytest

import safechem_core as sc
from safechem_core.demos import DEFAULT_HOLD_STEPS, collect_episodes, state_slice
from safechem_core.errors import ConfigError

pytest.importorskip("casadi")
needs_mujoco = pytest.mark.skipif(
    "mujoco" not in sc.available("simulator"), reason="mujoco simulator not registered"
)


@pytest.mark.sim
@needs_mujoco
def test_hold_steps_extend_the_same_successful_episodes_at_the_goal() -> None:
    base, _ = collect_episodes("mujoco", "lift", 2, seed=5, n_envs=2, hold_steps=0)
    held, _ = collect_episodes("mujoco", "lift", 2, seed=5, n_envs=2, hold_steps=12)
    assert [e.episode for e in held] == [e.episode for e in base]
    for b, h in zip(base, held):
        assert b.success and h.success
        assert h.length == b.length + 12  # the success condition held throughout
        np.testing.assert_array_equal(h.actions[: b.length], b.actions)  # same episode
        np.testing.assert_array_equal(h.obs[: b.length], b.obs)
        assert h.dones[-1] == 1 and h.dones[:-1].sum() == 0
        goal_dist = np.linalg.norm(h.obs[b.length :, 23:26] - h.obs[b.length :, 26:29], axis=1)
        assert goal_dist.max() <= 0.02  # lift.toml goal_tol_m: still held at the goal


def test_negative_hold_steps_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="hold_steps=-1"):
        collect_episodes("mujoco", "lift", 1, hold_steps=-1)


@pytest.mark.sim
@needs_mujoco
def test_default_demos_end_at_rest_with_clean_labels_beside_the_executed_noise() -> None:
    eps, _ = collect_episodes("mujoco", "lift", 2, seed=6, n_envs=2)
    for ep in eps:
        assert ep.success
        speed = np.linalg.norm(ep.obs[-1, 16:23])
        assert speed < 0.15, speed  # DEFAULT_HOLD_STEPS lets the arm stop at the goal
        executed = ep.states[:, state_slice("executed_action")]
        gap = np.abs(executed[:, :7] - ep.actions[:, :7]).max(axis=1)
        # DART-style: the noise is executed in free motion, the label is the clean target
        assert gap.max() > 1e-4 and gap.max() < 0.05
        np.testing.assert_array_equal(executed[:, 7], ep.actions[:, 7])
    assert DEFAULT_HOLD_STEPS > 0
