"""`MujocoTaskEnv` takes its settings from `MujocoConfig`, the one source of their defaults."""

from __future__ import annotations

import inspect

import pytest

_engine = pytest.importorskip("mujoco")

from safechem_mujoco.config import MujocoConfig  # noqa: E402
from safechem_mujoco.env import MujocoTaskEnv  # noqa: E402

import safechem_core  # noqa: E402
from safechem_core.errors import ConfigError  # noqa: E402

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane


def test_the_constructor_takes_the_model_and_repeats_no_default() -> None:
    params = inspect.signature(MujocoTaskEnv.__init__).parameters.values()
    with_defaults = {p.name for p in params if p.default is not inspect.Parameter.empty}
    assert with_defaults == {"config", "description"}
    env = MujocoTaskEnv(task="lift")
    try:
        assert env.config == MujocoConfig(task="lift") and env.n_envs == 1
    finally:
        env.close()
    env = safechem_core.make_env("mujoco", "lift", n_envs=2, seed=0)
    try:
        assert isinstance(env, MujocoTaskEnv) and env.config == MujocoConfig(
            task="lift", n_envs=2, seed=0
        )
    finally:
        env.close()


def test_a_misspelled_or_positional_setting_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="'timestep'"):
        MujocoTaskEnv(task="lift", timestep=0.001)
    with pytest.raises(ConfigError, match="not a MujocoConfig"):
        MujocoTaskEnv("lift")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="'task' is missing"):
        MujocoTaskEnv()
