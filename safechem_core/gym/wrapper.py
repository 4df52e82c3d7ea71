"""`ShieldWrapper`: a `Shield` inside any single Gymnasium env that provides the task state.

    env = ShieldWrapper(gym.make("safechem/Lift-v0", sim="mujoco"), shield)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    info["shield"]["source"]   # "learned", "backup" or "hold"

What the wrapped env must provide: the SDK's 29-D observation (`safechem_core.layout`), the
8-D action (7 joint targets in rad + gripper width in m), and the privileged state the backup
reads, as a `TaskState` with ``n_envs = 1``: from ``env.unwrapped.task_state()`` (the SDK's
own envs have it) or, for another env, from a `state_fn(env) -> TaskState` you pass.

Who acts: with ``agent_action=False`` (default) the Shield's action is executed, the learned
policy being the Shield's estimator, and the action given to `step` is ignored (so an
evaluation loop, a video recorder or `check_env` can drive it as is); with ``agent_action=True``
the given action is executed while the Shield says ``"learned"`` (the estimator then only
monitors, e.g. an ensemble watching an RL agent) and the backup's or the hold's replaces it
once the Shield hands over. The Shield's per-step record (`ShieldInfo`, env 0) is
``info["shield"]`` without its wall time (the same seed and actions give the same infos, as
Gymnasium's checker asks); the full record, timing included, is `last_shield_info`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from ..errors import ConfigError
from ..interfaces import TaskState
from ..layout import ACTION_DIM, OBS_DIM


def _scalar_info(info: Any) -> dict[str, Any]:
    """The Shield's record for env 0 as plain values (what a single env's `info` holds)."""
    out: dict[str, Any] = {}
    for key, value in info.as_dict().items():
        if key == "estimator_time_s":  # wall time: Gymnasium's checker wants infos repeatable
            continue
        if isinstance(value, list):
            out[key] = value[0]
        elif isinstance(value, np.ndarray) and key != "member_actions":
            out[key] = value[0].item() if value.ndim == 1 else value[0].copy()
        else:
            out[key] = value
    return out


def _unwrapped_state(env: Any) -> TaskState:
    state: TaskState = env.unwrapped.task_state()
    return state


class ShieldWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Runs `shield` every step of a single env (see the module doc for what it needs).

    Args:
        env: a single Gymnasium env in the SDK's observation / action layout.
        shield: a `safechem_core.Shield` (its estimator, switcher, backup, thresholds).
        agent_action: execute the caller's action under learned control (module doc).
        state_fn: returns the `TaskState` (n_envs = 1) of `env` after its last reset / step;
            default ``env.unwrapped.task_state()``.
    """

    def __init__(
        self,
        env: gym.Env,
        shield: Any,
        *,
        agent_action: bool = False,
        state_fn: Callable[[gym.Env], TaskState] | None = None,
    ) -> None:
        # recorded so that `env.spec` can rebuild the wrapper (gym.make(env.spec) does, and
        # Gymnasium's checker with it); the rebuilt one holds a deep copy of the Shield
        gym.utils.RecordConstructorArgs.__init__(
            self, shield=shield, agent_action=agent_action, state_fn=state_fn
        )
        gym.Wrapper.__init__(self, env)
        if state_fn is None and not callable(getattr(env.unwrapped, "task_state", None)):
            raise ConfigError(
                f"ShieldWrapper: {type(env.unwrapped).__name__} has no task_state(); the "
                "Shield's backup needs the privileged TaskState. Fix: pass state_fn=lambda "
                "env: TaskState(...) built from your env's state"
            )
        shape = getattr(env.observation_space, "shape", None)
        if shape != (OBS_DIM,) or getattr(env.action_space, "shape", None) != (ACTION_DIM,):
            raise ConfigError(
                f"ShieldWrapper: the env's spaces are {shape} / "
                f"{getattr(env.action_space, 'shape', None)}; the Shield needs the SDK's "
                f"({OBS_DIM},) observation and ({ACTION_DIM},) action. Fix: wrap an env in the "
                "layout of safechem_core.layout"
            )
        self.shield = shield
        self.agent_action = bool(agent_action)
        self._state_fn = state_fn or _unwrapped_state
        self._obs: np.ndarray | None = None
        #: the Shield's complete `ShieldInfo` of the last step (None before the first)
        self.last_shield_info: Any = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.shield.reset(n_envs=1)  # a fresh episode for the estimator, switcher, backup
        self._obs = np.asarray(obs, dtype=np.float64)
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, Any, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise gym.error.ResetNeeded("ShieldWrapper.step() before reset(); call reset()")
        state = self._state_fn(self.env)
        shielded, record = self.shield.step(self._obs[None], state)
        self.last_shield_info = record
        executed = np.asarray(shielded[0], dtype=np.float64)
        if self.agent_action and record.source[0] == "learned":
            executed = np.asarray(action, dtype=np.float64).reshape(ACTION_DIM)
        obs, reward, terminated, truncated, info = self.env.step(executed)
        self._obs = np.asarray(obs, dtype=np.float64)
        info = dict(info)
        info["shield"] = _scalar_info(record)
        info["executed_action"] = executed
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self.shield.close()
        super().close()


class ShieldVectorWrapper(gym.vector.VectorWrapper):
    """Runs `shield` over every env of a vector env (one batched Shield step per step).

    The vector env must use next-step autoreset (`TaskVectorEnv` does): an env that ended is
    reset by the following step, after which its Shield state (switch, window, backup phase)
    is reset too. The task state comes from ``env.unwrapped.task_state()`` (`TaskVectorEnv`
    has it) or `state_fn`, a `TaskState` with ``n_envs = num_envs``. `agent_action` as for
    `ShieldWrapper`, per env. `infos` gain ``shield_source`` (object array: ``"learned"`` /
    ``"backup"`` / ``"hold"``) and ``shield_switched`` (bool), each with its ``_key`` mask;
    the complete `ShieldInfo` of the last step is `last_shield_info`.
    """

    def __init__(
        self,
        env: Any,
        shield: Any,
        *,
        agent_action: bool = False,
        state_fn: Callable[[Any], TaskState] | None = None,
    ) -> None:
        super().__init__(env)
        if state_fn is None and not callable(getattr(env.unwrapped, "task_state", None)):
            raise ConfigError(
                f"ShieldVectorWrapper: {type(env.unwrapped).__name__} has no task_state(). "
                "Fix: pass state_fn=lambda envs: TaskState(...) for all envs"
            )
        mode = env.metadata.get("autoreset_mode")
        if mode is not None and getattr(mode, "value", mode) != "NextStep":
            raise ConfigError(
                f"ShieldVectorWrapper: autoreset_mode={mode}; it follows next-step autoreset "
                "only. Fix: build the vector env with AutoresetMode.NEXT_STEP"
            )
        self.shield = shield
        self.agent_action = bool(agent_action)
        self._state_fn = state_fn or _unwrapped_state
        self._obs: np.ndarray | None = None
        self._ended = np.zeros(env.num_envs, dtype=bool)
        self.last_shield_info: Any = None

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        mask = None if options is None else options.get("reset_mask")
        obs, infos = self.env.reset(seed=seed, options=options)  # type: ignore[arg-type]
        if mask is None or self._obs is None:
            self.shield.reset(n_envs=self.num_envs)
            self._ended[:] = False
        else:
            self.shield.reset(mask=np.asarray(mask, dtype=bool))
            self._ended[np.asarray(mask, dtype=bool)] = False
        self._obs = np.asarray(obs, dtype=np.float64)
        return obs, infos

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._obs is None:
            raise gym.error.ResetNeeded("ShieldVectorWrapper.step() before reset()")
        shielded, record = self.shield.step(self._obs, self._state_fn(self.env))
        self.last_shield_info = record
        executed = np.array(shielded, dtype=np.float64)
        if self.agent_action:
            learned = np.array([s == "learned" for s in record.source])
            executed[learned] = np.asarray(actions, dtype=np.float64)[learned]
        obs, reward, terminated, truncated, infos = self.env.step(executed)
        if self._ended.any():  # these envs were just autoreset: a new episode for the Shield
            self.shield.reset(mask=self._ended.copy())
        self._ended = np.asarray(terminated, bool) | np.asarray(truncated, bool)
        self._obs = np.asarray(obs, dtype=np.float64)
        infos = dict(infos)
        infos["shield_source"] = np.array(record.source, dtype=object)
        infos["shield_switched"] = record.switched.copy()
        infos["_shield_source"] = np.ones(self.num_envs, dtype=bool)
        infos["_shield_switched"] = np.ones(self.num_envs, dtype=bool)
        return obs, reward, terminated, truncated, infos

    def close(self, **kwargs: Any) -> None:
        self.shield.close()
        super().close(**kwargs)
