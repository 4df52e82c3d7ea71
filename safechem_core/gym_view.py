"""A Gymnasium view of one environment of any registered simulator.

    env = safechem_core.gym_env("mujoco", "lift", seed=0)
    obs, info = env.reset(seed=0)          # obs: (29,) float64
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

The wrapped `TaskEnv` is built by `safechem_core.make_env` with ``n_envs=1``; `gymnasium` is
imported only when this is first used. Registered ids (``gym.make("safechem/Lift-v0",
sim="mujoco")``), the batched env as a vector env and the `ShieldWrapper` live in
`safechem_core.gym`.
"""

from __future__ import annotations

import functools
from typing import Any, ClassVar

import numpy as np

from .errors import require
from .interfaces import TaskEnv
from .layout import ACTION_DIM, CONTROL_HZ, OBS_DIM


def _single(info: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in info.items():
        if isinstance(value, np.ndarray) and value.shape[:1] == (1,):
            out[key] = value[0].item() if value.ndim == 1 else value[0]
        elif isinstance(value, list | tuple) and len(value) == 1:
            out[key] = value[0]
        else:
            out[key] = value
    return out


@functools.lru_cache(maxsize=1)
def _env_class() -> type:
    gym = require("gymnasium", "gym")
    from gymnasium import spaces

    class GymTaskEnv(gym.Env):  # type: ignore[name-defined]
        """One env of a `TaskEnv` as a `gymnasium.Env` (Box spaces, float64).

        Observation `(29,)` in the SDK layout; action `(8,)`: 7 joint targets (rad, within
        the joint limits) + gripper opening width (m, 0..0.08). `info` carries ``success``,
        ``safety_violation`` (bool) and ``violation_kind`` (None or the kind) every step.
        """

        metadata: ClassVar[dict[str, Any]] = {
            "render_modes": ["rgb_array"],
            "render_fps": int(CONTROL_HZ),
        }

        def __init__(self, env: TaskEnv, render_mode: str | None = None) -> None:
            if env.n_envs != 1:
                raise ValueError(
                    f"GymTaskEnv wraps a single env; got n_envs={env.n_envs}. Fix: build the "
                    "TaskEnv with n_envs=1 (or use the TaskEnv's batched API directly)"
                )
            if render_mode not in (None, "rgb_array"):
                raise ValueError(f"render_mode={render_mode!r}; use None or 'rgb_array'")
            self.task_env = env
            self.render_mode = render_mode
            self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64)
            self.action_space = spaces.Box(
                low=np.asarray(env.action_low, dtype=np.float64),
                high=np.asarray(env.action_high, dtype=np.float64),
                shape=(ACTION_DIM,),
                dtype=np.float64,
            )

        def reset(
            self, *, seed: int | None = None, options: dict[str, Any] | None = None
        ) -> tuple[np.ndarray, dict[str, Any]]:
            super().reset(seed=seed)
            obs, info = self.task_env.reset(seed=seed)
            return obs[0].copy(), _single(info)

        def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
            a = np.asarray(action, dtype=np.float64)
            if a.shape != (ACTION_DIM,):
                raise ValueError(
                    f"action has shape {a.shape}; expected ({ACTION_DIM},): 7 joint targets "
                    "(rad) + the gripper opening width (m)"
                )
            obs, reward, terminated, truncated, info = self.task_env.step(a[None])
            return (
                obs[0].copy(),
                float(reward[0]),
                bool(terminated[0]),
                bool(truncated[0]),
                _single(info),
            )

        def task_state(self) -> Any:
            """The privileged `TaskState` (n_envs = 1) after the last reset / step: what
            `safechem_core.gym.ShieldWrapper` hands the Shield's backup."""
            return self.task_env.task_state()

        def render(self) -> np.ndarray | None:
            if self.render_mode is None:
                return None
            return self.task_env.render(0)

        def close(self) -> None:
            self.task_env.close()

    return GymTaskEnv


def gym_env(simulator: str, task: str, *, render_mode: str | None = None, **config: Any) -> Any:
    """A single-env `gymnasium.Env` of `task` in `simulator` (config as for `make_env`).

    Args:
        simulator: a registered simulator name, e.g. ``"mujoco"``.
        task: ``"lift"``, ``"pick_place"`` or ``"insertion"``.
        render_mode: None or ``"rgb_array"``.
        **config: the simulator's config fields (``seed``, ``max_episode_steps`` ...);
            ``n_envs`` is always 1.
    """
    from . import make_env

    if config.pop("n_envs", 1) != 1:
        raise ValueError("gym_env builds a single env; drop n_envs (or pass n_envs=1)")
    env = make_env(simulator, task, n_envs=1, **config)
    return _env_class()(env, render_mode=render_mode)
