"""Per-env episode seeds: an episode depends on its seed only, not on the slot it runs in."""

from __future__ import annotations

import numpy as np
import pytest

from safechem_core.tasks import load_task
from safechem_core.tasks.episode import EpisodeSampler


@pytest.mark.parametrize("task", ["lift", "pick_place", "insertion"])
def test_array_seed_gives_the_single_env_episode_of_each_seed(task: str) -> None:
    spec = load_task(task)
    seeds = np.array([7, 3, 11, 3])
    batch = EpisodeSampler(spec, n_envs=4).draw(seed=seeds)
    for slot, s in enumerate(seeds):
        alone = EpisodeSampler(spec, n_envs=1).draw(seed=int(s))[0]
        assert batch[slot] == alone
    # a masked draw with an array touches only the masked slots, with their own seeds
    sampler = EpisodeSampler(spec, n_envs=4, seed=0)
    mask = np.array([False, True, False, True])
    part = sampler.draw(seed=np.array([0, 11, 0, 7]), mask=mask)
    assert set(part) == {1, 3}
    assert part[1] == batch[2] and part[3] == batch[0]


def test_bad_seed_arrays_are_refused() -> None:
    sampler = EpisodeSampler(load_task("lift"), n_envs=3)
    with pytest.raises(ValueError, match=r"expected \(3,\) ints"):
        sampler.draw(seed=np.array([1, 2]))
    with pytest.raises(ValueError, match=r"expected \(3,\) ints"):
        sampler.draw(seed=np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="must be >= 0"):
        sampler.draw(seed=np.array([1, -2, 3]))


@pytest.mark.sim
@pytest.mark.parametrize("sim", ["mujoco", "pybullet"])
def test_simulators_reset_each_env_from_its_own_seed(sim: str) -> None:
    pytest.importorskip(sim)
    import safechem_core

    batch = safechem_core.make_env(sim, "lift", n_envs=2, seed=0)
    single = safechem_core.make_env(sim, "lift", n_envs=1, seed=0)
    try:
        assert batch.seeds_per_env
        obs, _ = batch.reset(seed=np.array([5, 9]))
        alone, _ = single.reset(seed=9)
        np.testing.assert_array_equal(obs[1], alone[0])
    finally:
        batch.close()
        single.close()
