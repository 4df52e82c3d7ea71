"""Each engine's task env takes its settings from its config model, the one source of their
defaults (MuJoCo's `MujocoConfig`, PyBullet's `PybulletConfig`)."""

from __future__ import annotations

import importlib
import inspect
from typing import Any

import pytest

import safechem_core
from safechem_core.errors import ConfigError

pytestmark = pytest.mark.sim  # needs a physics engine: outside the `-m "not sim"` lane

#: simulator -> (engine module, plugin package, env class, config class)
ENGINES = {
    "mujoco": ("mujoco", "safechem_mujoco", "MujocoTaskEnv", "MujocoConfig"),
    "pybullet": ("pybullet", "safechem_pybullet", "PybulletTaskEnv", "PybulletConfig"),
}


def _classes(sim: str) -> tuple[Any, Any]:
    engine, package, env_name, config_name = ENGINES[sim]
    pytest.importorskip(engine)
    env_cls = getattr(importlib.import_module(f"{package}.env"), env_name)
    config_cls = getattr(importlib.import_module(f"{package}.config"), config_name)
    return env_cls, config_cls


@pytest.mark.parametrize("sim", sorted(ENGINES))
def test_the_constructor_takes_the_model_and_repeats_no_default(sim: str) -> None:
    env_cls, config_cls = _classes(sim)
    params = inspect.signature(env_cls.__init__).parameters.values()
    with_defaults = {p.name for p in params if p.default is not inspect.Parameter.empty}
    assert with_defaults == {"config", "description"}
    env = env_cls(task="lift")
    try:
        assert env.config == config_cls(task="lift") and env.n_envs == 1
    finally:
        env.close()
    env = safechem_core.make_env(sim, "lift", n_envs=2, seed=0)
    try:
        assert isinstance(env, env_cls)
        assert env.config == config_cls(task="lift", n_envs=2, seed=0)
    finally:
        env.close()


@pytest.mark.parametrize("sim", sorted(ENGINES))
def test_a_misspelled_or_positional_setting_is_a_config_error(sim: str) -> None:
    env_cls, config_cls = _classes(sim)
    with pytest.raises(ConfigError, match="'timestep'"):
        env_cls(task="lift", timestep=0.001)
    with pytest.raises(ConfigError, match=f"not a {config_cls.__name__}"):
        env_cls("lift")
    with pytest.raises(ConfigError, match="'task' is missing"):
        env_cls()
