"""A batched `TaskEnv` as a Gymnasium vector env (one simulator, `num_envs` envs, one step).

Gymnasium's conventions, so vector wrappers and training code work unchanged: next-step
autoreset (an env that terminated or truncated is reset by the following `step`, whose action
for it is ignored: it holds its joints while the others move, and its row returns the new
episode's first observation with reward 0), ``reset(seed=s)`` seeds env i with ``s + i`` as
`SyncVectorEnv` does (so, for a simulator with ``seeds_per_env``, the vector env and
``SyncVectorEnv`` over single envs produce the same episodes), ``options={"reset_mask": m}``
resets only some envs, and `infos` hold one array per key with a ``_key`` mask.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..interfaces import TaskEnv, TaskState
from ..layout import ACTION_DIM, CONTROL_HZ, GRIPPER, JOINT_POS, OBS_DIM

_INFO_KEYS = ("success", "safety_violation", "violation_kind")


def _infos(info: dict[str, Any], n: int, rows: np.ndarray) -> dict[str, Any]:
    """The TaskEnv's per-env info as Gymnasium vector infos (array + ``_key`` mask)."""
    out: dict[str, Any] = {}
    for key in _INFO_KEYS:
        if key not in info:
            continue
        value = info[key]
        if key == "violation_kind":
            arr = np.empty(n, dtype=object)
            arr[:] = list(value)
        else:
            arr = np.asarray(value, dtype=bool)
        out[key] = arr
        out[f"_{key}"] = rows.copy()
    return out


class TaskVectorEnv(VectorEnv):
    """`num_envs` envs of one `TaskEnv` as a `gymnasium.vector.VectorEnv` (module doc).

    Args:
        task_env: the batched env (its `n_envs` is `num_envs`); the vector env owns it.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - Gymnasium reads it from the class
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_fps": int(CONTROL_HZ),
    }

    def __init__(self, task_env: TaskEnv) -> None:
        self.task_env = task_env
        self.num_envs = int(task_env.n_envs)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)
        self.single_action_space = spaces.Box(
            np.asarray(task_env.action_low, dtype=np.float64),
            np.asarray(task_env.action_high, dtype=np.float64),
            (ACTION_DIM,),
            np.float64,
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._obs = np.zeros((self.num_envs, OBS_DIM))

    def _seed(self, seed: int | list[int] | None) -> int | np.ndarray | None:
        if seed is None:
            return None
        seeds = (
            np.asarray(seed, dtype=np.int64)
            if isinstance(seed, list | tuple | np.ndarray)
            else int(seed) + np.arange(self.num_envs, dtype=np.int64)
        )
        if seeds.shape != (self.num_envs,):
            raise ValueError(
                f"seed has {seeds.size} entries for {self.num_envs} envs. Fix: pass an int or "
                "one seed per env"
            )
        if not self.task_env.seeds_per_env:  # one batch seed: the first env's
            return int(seeds[0])
        return seeds

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every env (or those in ``options["reset_mask"]``); `(obs (n, 29), infos)`."""
        mask = None if options is None else options.get("reset_mask")
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"reset_mask has shape {mask.shape}, expected ({self.num_envs},)")
        obs, info = self.task_env.reset(seed=self._seed(seed), mask=mask)
        rows = np.ones(self.num_envs, dtype=bool) if mask is None else mask
        self._autoreset[rows] = False
        self._obs = np.asarray(obs, dtype=np.float64).copy()
        return self._obs.copy(), _infos(info, self.num_envs, rows)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control step of every env (next-step autoreset of the envs that ended)."""
        a = np.array(actions, dtype=np.float64)
        if a.shape != (self.num_envs, ACTION_DIM):
            raise ValueError(
                f"actions have shape {a.shape}; expected ({self.num_envs}, {ACTION_DIM}). Fix: "
                "one row per env: 7 joint targets (rad) + the gripper opening width (m)"
            )
        ended = self._autoreset.copy()
        if ended.any():  # ignored actions: the ended envs hold still until their reset below
            a[ended, :7] = self._obs[ended][:, JOINT_POS]
            a[ended, 7] = self._obs[ended][:, GRIPPER].sum(axis=1)
        obs, reward, terminated, truncated, info = self.task_env.step(a)
        obs = np.asarray(obs, dtype=np.float64).copy()
        reward = np.asarray(reward, dtype=np.float64).copy()
        terminated = np.asarray(terminated, dtype=bool).copy()
        truncated = np.asarray(truncated, dtype=bool).copy()
        infos = _infos(info, self.num_envs, ~ended)
        if ended.any():
            obs_reset, info_reset = self.task_env.reset(mask=ended)
            obs[ended] = np.asarray(obs_reset)[ended]
            reward[ended], terminated[ended], truncated[ended] = 0.0, False, False
            for key, value in _infos(info_reset, self.num_envs, ended).items():
                if not key.startswith("_") and key in infos:
                    infos[key][ended] = value[ended]
                    infos[f"_{key}"] |= ended
        self._autoreset = terminated | truncated
        self._obs = obs
        return obs.copy(), reward, terminated, truncated, infos

    def task_state(self) -> TaskState:
        """The privileged state of every env after the last reset / step."""
        return self.task_env.task_state()

    def close_extras(self, **kwargs: Any) -> None:
        self.task_env.close()


def make_vector(num_envs: int = 1, *, task: str, sim: str = "mujoco", **config: Any) -> Any:
    """The ``vector_entry_point`` of every ``safechem/...`` id (config as for `make_env`)."""
    from .. import make_env

    config.pop("render_mode", None)  # the vector env does not render
    return TaskVectorEnv(make_env(sim, task, n_envs=num_envs, **config))


__all__ = ["TaskVectorEnv", "make_vector"]
