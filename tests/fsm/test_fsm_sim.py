"""The FSM backup and the demonstrator in the simulators: the conformance kit, and (slow)
seeded episodes from reset and after a takeover."""

from __future__ import annotations

import numpy as np
import pytest

import safechem_core as sc
from safechem_core.testing import check_backup_controller

pytest.importorskip("casadi")

from safechem_fsm.trials import run_from_reset, run_takeover

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane

TASKS = ("lift", "pick_place", "insertion")


def _simulators() -> list[str]:
    names = sc.available("simulator")
    assert isinstance(names, list)
    return [s for s in ("mujoco", "pybullet") if s in names]


SIMS = _simulators()


@pytest.mark.parametrize("sim", SIMS)
@pytest.mark.parametrize("policy", ["fsm", "fsm-demo"])
@pytest.mark.parametrize("task", TASKS)
def test_conformance_kit(sim: str, policy: str, task: str) -> None:
    check_backup_controller(
        lambda: sc.create("backup", policy, task=task),
        lambda: sc.make_env(sim, task, n_envs=2, seed=0),
        n_steps=20,
    )


@pytest.mark.slow
@pytest.mark.parametrize("sim", SIMS)
@pytest.mark.parametrize("task", TASKS)
def test_backup_and_demonstrator_from_reset(sim: str, task: str) -> None:
    n = 8 if sim == "mujoco" else 4  # PyBullet steps ~3x slower: fewer episodes
    env = sc.make_env(sim, task, n_envs=n, seed=0)
    try:
        backup = run_from_reset(env, sc.create("backup", "fsm"), n, seed=100)
        demo = run_from_reset(env, sc.create("backup", "fsm-demo", seed=1), n, seed=100)
    finally:
        env.close()
    # 100-episode figures are measured by bench/bench_fsm.py eval; here a smoke-sized bound
    assert backup.success >= n - 1 and backup.violations == 0, backup.as_dict()
    assert demo.success >= n - 1, demo.as_dict()
    # the demonstrator is clearly faster than the conservative backup
    assert np.mean(demo.steps) < 0.9 * np.mean(backup.steps)


@pytest.mark.slow
def test_takeover_from_a_stopped_demonstrator() -> None:
    if "mujoco" not in SIMS:
        pytest.skip("mujoco simulator not registered")
    env = sc.make_env("mujoco", "lift", n_envs=8, seed=0, max_episode_steps=700)
    try:
        counts = run_takeover(
            env, sc.create("backup", "fsm-demo", seed=2), sc.create("backup", "fsm"), 8,
            seed=3, noise_rad=0.05,
        )  # fmt: skip
    finally:
        env.close()
    assert counts.episodes >= 8
    assert counts.success_recoverable >= 0.9 * counts.recoverable - 1e-9, counts.as_dict()
    assert counts.caused == 0, counts.as_dict()  # no drop or tilt that was not under way
