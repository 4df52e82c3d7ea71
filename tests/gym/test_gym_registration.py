"""Gymnasium: registered ids, the vector env, the ShieldWrapper, through Gymnasium's checkers."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import safechem_core  # noqa: E402
import safechem_core.gym as sgym  # noqa: E402
from safechem_core.errors import ConfigError  # noqa: E402


def _check(env: Any) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Box-range advice (joint limits are not [-1, 1])
        check_env(env, skip_render_check=True)


def _shield(n_members: int = 3) -> Any:
    est = safechem_core.create("estimator", "toy", n_members=n_members, spread=1e-3)
    rng = np.random.default_rng(0)
    samples = rng.gamma(2.0, 1e-6, size=(400, 7))
    thresholds = safechem_core.create("calibrator", "kde").calibrate(samples, (0.9, 0.95, 0.99))
    return safechem_core.Shield(
        est,
        safechem_core.create("switcher", "peak-window", window=5, n_peaks=2),
        safechem_core.create("backup", "toy"),
        thresholds,
    )


def test_every_id_is_registered_and_importable_by_module_path() -> None:
    for env_id in sgym.ENV_IDS:
        assert env_id in gym.registry
    env = gym.make("safechem_core.gym:safechem/Toy-v0")
    assert env.observation_space.shape == (29,) and env.action_space.shape == (8,)
    env.close()


def test_make_toy_passes_check_env() -> None:
    env = gym.make("safechem/Toy-v0", seed=0)
    _check(env.unwrapped)
    env.close()


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.parametrize(
    "env_id", ["safechem/Lift-v0", "safechem/PickPlace-v0", "safechem/Insertion-v0"]
)
@pytest.mark.parametrize("sim", ["mujoco", "pybullet"])
def test_make_every_task_passes_check_env(env_id: str, sim: str) -> None:
    pytest.importorskip(sim)
    env = gym.make(env_id, sim=sim, seed=0)
    _check(env.unwrapped)
    obs, _ = env.reset(seed=2)
    assert obs.shape == (29,)
    env.close()


def test_vector_env_matches_sync_vector_env_over_autoresets() -> None:
    """The reference: Gymnasium's own SyncVectorEnv over single envs, same seeds, same actions."""
    kwargs = {"max_episode_steps": 4}
    ours = gym.make_vec("safechem/Toy-v0", num_envs=3, **kwargs)
    ref = gym.make_vec("safechem/Toy-v0", num_envs=3, vectorization_mode="sync", **kwargs)
    assert isinstance(ours.unwrapped, sgym.TaskVectorEnv)
    assert ours.metadata["autoreset_mode"] == ref.metadata["autoreset_mode"]
    assert ours.single_action_space == ref.single_action_space
    o1, _ = ours.reset(seed=5)
    o2, _ = ref.reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    ours.action_space.seed(1)
    for _ in range(11):  # three episodes of 4 steps: truncation and next-step autoreset
        act = ours.action_space.sample()
        r1, r2 = ours.step(act), ref.step(act)
        for a, b in zip(r1[:4], r2[:4]):
            np.testing.assert_allclose(a, b, atol=1e-12)
    assert o1 in ours.observation_space
    ours.close()
    ref.close()


def test_vector_env_partial_reset_and_vector_wrappers() -> None:
    envs = gym.wrappers.vector.RecordEpisodeStatistics(
        gym.make_vec("safechem/Toy-v0", num_envs=2, max_episode_steps=3)
    )
    obs, info = envs.reset(seed=0)
    for _ in range(3):
        obs, _reward, _term, trunc, info = envs.step(envs.action_space.sample())
    assert trunc.all() and info["_episode"].all()  # the wrapper saw both episodes end
    obs, *_ = envs.step(envs.action_space.sample())  # next-step autoreset
    before = obs.copy()
    again, _ = envs.reset(options={"reset_mask": np.array([True, False])})
    np.testing.assert_array_equal(again[1], before[1])
    with pytest.raises(ValueError, match=r"\(2, 8\)"):
        envs.step(np.zeros((3, 8)))
    envs.close()


def test_shield_wrapper_passes_check_env_and_reports_the_shield() -> None:
    wrapped = sgym.ShieldWrapper(gym.make("safechem/Toy-v0", seed=0), _shield())
    _check(wrapped)
    wrapped.reset(seed=3)
    sources = []
    for _ in range(120):
        _obs, _reward, term, trunc, info = wrapped.step(wrapped.action_space.sample())
        sources.append(info["shield"]["source"])
        if term or trunc:
            break
    assert set(sources) <= {"learned", "backup", "hold"}
    assert info["success"] or sources[-1] != "learned" or trunc
    wrapped.close()


def test_shield_wrapper_agent_action_runs_until_the_shield_hands_over() -> None:
    wrapped = sgym.ShieldWrapper(gym.make("safechem/Toy-v0"), _shield(), agent_action=True)
    wrapped.reset(seed=1)
    held = np.zeros(8)
    _, _, _, _, info = wrapped.step(held)
    if info["shield"]["source"] == "learned":
        np.testing.assert_array_equal(info["executed_action"], held)
    wrapped.close()


def test_shield_wrapper_needs_the_task_state() -> None:
    class Bare(gym.Env):  # the right spaces but no task_state()
        observation_space = gym.spaces.Box(-np.inf, np.inf, (29,), np.float64)
        action_space = gym.spaces.Box(-1.0, 1.0, (8,), np.float64)

    with pytest.raises(ConfigError, match="state_fn"):
        sgym.ShieldWrapper(Bare(), _shield())


def test_shield_vector_wrapper_restarts_the_shield_of_autoreset_envs() -> None:
    envs = gym.wrappers.vector.RecordEpisodeStatistics(
        sgym.ShieldVectorWrapper(
            gym.make_vec("safechem/Toy-v0", num_envs=3, max_episode_steps=5), _shield()
        )
    )
    inner = envs.env
    envs.reset(seed=0)
    steps = []
    for _ in range(8):
        *_, info = envs.step(envs.action_space.sample())
        steps.append(inner.last_shield_info.step.copy())
        assert info["_shield_source"].all() and set(info["shield_source"]) <= {
            "learned", "backup", "hold",
        }  # fmt: skip
    # the Shield's step counter of every env: 0..4, the autoreset step 5, then 0 again
    assert [int(s[0]) for s in steps] == [0, 1, 2, 3, 4, 5, 0, 1]
    envs.close()
