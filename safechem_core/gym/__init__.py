"""Gymnasium: registered ids for every task, the batched env as a vector env, `ShieldWrapper`.

    import gymnasium as gym
    import safechem_core.gym  # registers the ids; or gym.make("safechem_core.gym:safechem/...")

    env = gym.make("safechem/Lift-v0", sim="mujoco")                  # one env, Box spaces
    envs = gym.make_vec("safechem/Lift-v0", num_envs=8, sim="mujoco")  # the batched TaskEnv
    env = ShieldWrapper(gym.make("safechem/Toy-v0"), shield)           # a Shield in the loop

Ids: ``safechem/Lift-v0``, ``safechem/PickPlace-v0``, ``safechem/Insertion-v0`` (``sim`` any
registered simulator that serves the task: ``"mujoco"`` (default), ``"pybullet"``) and
``safechem/Toy-v0`` (the physics-free toy double, ``sim="toy"``). Other keyword arguments go
to the simulator's config (``seed``, ``max_episode_steps`` ...). Episodes truncate inside the
env (the task's own limit), so no `TimeLimit` is added. `gym.make_vec` uses the vector entry
point by default: one `TaskEnv` with ``n_envs = num_envs`` (`TaskVectorEnv`), not
``num_envs`` separate simulators.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from ..gym_view import gym_env
from .vector import TaskVectorEnv, make_vector
from .wrapper import ShieldVectorWrapper, ShieldWrapper

#: id -> (task, default simulator)
ENV_IDS: dict[str, tuple[str, str]] = {
    "safechem/Lift-v0": ("lift", "mujoco"),
    "safechem/PickPlace-v0": ("pick_place", "mujoco"),
    "safechem/Insertion-v0": ("insertion", "mujoco"),
    "safechem/Toy-v0": ("toy", "toy"),
}


def make_single(*, task: str, sim: str = "mujoco", **config: Any) -> Any:
    """The ``entry_point`` of every ``safechem/...`` id: `safechem_core.gym_env`."""
    return gym_env(sim, task, **config)


def register_envs() -> None:
    """Register every id with Gymnasium (idempotent; done when this module is imported)."""
    for env_id, (task, sim) in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="safechem_core.gym:make_single",
            vector_entry_point="safechem_core.gym.vector:make_vector",
            kwargs={"task": task, "sim": sim},
            disable_env_checker=False,
        )


register_envs()

__all__ = [
    "ENV_IDS",
    "ShieldVectorWrapper",
    "ShieldWrapper",
    "TaskVectorEnv",
    "make_single",
    "make_vector",
    "register_envs",
]
