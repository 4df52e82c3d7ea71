"""The Gymnasium view of one env passes Gymnasium's own checker."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")

import safechem_core
from safechem_core.errors import RenderUnavailable

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane


@pytest.mark.parametrize("task", ["lift", "pick_place", "insertion"])
def test_check_env_passes(task: str) -> None:
    from gymnasium.utils.env_checker import check_env

    env = safechem_core.gym_env("mujoco", task, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Box-range advice (joint limits are not [-1, 1])
        check_env(env, skip_render_check=True)
    env.close()


def test_spaces_and_a_step() -> None:
    env = safechem_core.gym_env("mujoco", "insertion", seed=1)
    assert env.observation_space.shape == (29,) and env.action_space.shape == (8,)
    np.testing.assert_allclose(env.action_space.high[7], 0.08)
    obs, info = env.reset(seed=4)
    assert obs.shape == (29,) and obs.dtype == np.float64
    hold = np.r_[obs[9:16], 0.08]
    _, reward, terminated, _, info = env.step(hold)
    assert isinstance(reward, float) and isinstance(terminated, bool)
    assert info["success"] is False and info["violation_kind"] is None
    again, _ = env.reset(seed=4)
    np.testing.assert_array_equal(again, obs)
    with pytest.raises(ValueError, match=r"\(8,\)"):
        env.step(np.zeros(7))
    env.close()


def test_render_mode_rgb_array() -> None:
    env = safechem_core.gym_env(
        "mujoco", "lift", seed=0, render_mode="rgb_array", render_width=64, render_height=48
    )
    env.reset(seed=0)
    try:
        frame = env.render()
    except RenderUnavailable as exc:
        pytest.skip(f"no OpenGL backend on this machine: {exc}")
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    env.close()


def test_only_single_envs() -> None:
    with pytest.raises(ValueError, match="single env"):
        safechem_core.gym_env("mujoco", "lift", n_envs=2)
