"""`check_simulator`: the contract every `TaskEnv` plugin must meet.

It reads the attributes `TaskEnv` declares: `n_envs` (an int >= 1), `simulator` (a str),
`seeds_per_env` (a bool; when True, ``reset(seed=array)`` must give env i the episode of
``seed[i]`` whatever its slot: checked by reversing the seeds), `control_dt_s` (> 0),
`observation_dim` / `action_dim` (29 / 8) and `action_low` / `action_high` ((8,), low < high);
then `reset(seed, mask)`, `step(action)`, `task_state()` and `close()`: seeding, shapes and
dtypes, unit TCP quaternions, the `info` keys (`success`, `safety_violation`,
`violation_kind`), the task state agreeing with the observation, masked resets, joint limits
and refused bad actions, determinism across instances.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..interfaces import TaskEnv, TaskState
from ..layout import ACTION_DIM, GRIPPER_OPEN_M, JOINT_POS, OBJECT_POS, OBS_DIM, TCP_QUAT
from ._checks import expect_array, expect_declared, fail

EnvFactory = Callable[[], TaskEnv]


def _hold_action(obs: np.ndarray) -> np.ndarray:
    action = np.zeros((obs.shape[0], ACTION_DIM))
    action[:, :7] = obs[:, JOINT_POS]
    action[:, 7] = GRIPPER_OPEN_M
    return action


def _check_attributes(env: TaskEnv) -> None:
    if not isinstance(env, TaskEnv):
        fail(env, "is not a TaskEnv", "subclass safechem_core.interfaces.TaskEnv")
    if not isinstance(env.n_envs, int) or env.n_envs < 1:
        fail(env, f"n_envs is {env.n_envs!r}", "set self.n_envs to the batch size (int >= 1)")
    expect_declared(env, "simulator", (str,), "name the engine, e.g. simulator = 'mujoco'")
    expect_declared(
        env, "seeds_per_env", (bool,), "True only when reset(seed=array) seeds env i from seed[i]"
    )
    dt = expect_declared(env, "control_dt_s", (float, int), "the control period in s (0.02)")
    if not dt > 0:
        fail(env, f"control_dt_s is {dt!r}", "the control period is positive (0.02 s at 50 Hz)")
    if env.observation_dim != OBS_DIM or env.action_dim != ACTION_DIM:
        fail(
            env,
            f"declares obs/action dims {env.observation_dim}/{env.action_dim}",
            f"keep the SDK layout: {OBS_DIM} observations, {ACTION_DIM} actions",
        )
    lo, hi = np.asarray(env.action_low), np.asarray(env.action_high)
    if lo.shape != (ACTION_DIM,) or hi.shape != (ACTION_DIM,) or not np.all(lo < hi):
        fail(
            env,
            f"action_low/high are {lo!r}/{hi!r}",
            "return (8,) arrays with low < high (joint limits, gripper 0..0.08 m)",
        )


def _check_reset(env: TaskEnv) -> np.ndarray:
    obs, info = env.reset(seed=3)
    expect_array(
        env, obs, "reset() observation", (env.n_envs, OBS_DIM), dtype_kind="f", finite=True
    )
    if obs.dtype != np.float64:
        fail(env, f"observation dtype is {obs.dtype}", "return float64 observations")
    if not isinstance(info, dict):
        fail(env, f"reset() info is a {type(info).__name__}", "return (obs, info) with a dict")
    norms = np.linalg.norm(obs[:, TCP_QUAT], axis=1)
    if not np.allclose(norms, 1.0, atol=1e-6):
        fail(env, f"TCP quaternion norms are {norms}", "report unit quaternions (w, x, y, z)")
    return obs


def _check_seeding(make: EnvFactory, env: TaskEnv, obs3: np.ndarray) -> None:
    again, _ = env.reset(seed=3)
    if not np.array_equal(obs3, again):
        fail(
            env,
            "reset(seed=3) twice gave different observations",
            "seed your randomiser from the `seed` argument (never the engine's RNG)",
        )
    other = make()
    try:
        fresh, _ = other.reset(seed=3)
    finally:
        other.close()
    if not np.array_equal(obs3, fresh):
        fail(
            env,
            "two envs reset with seed=3 gave different observations",
            "derive every random draw from the seed, not from process state",
        )
    obs4, _ = env.reset(seed=4)
    if np.array_equal(obs3[:, OBJECT_POS], obs4[:, OBJECT_POS]) and np.array_equal(
        obs3[:, OBJECT_POS.stop :], obs4[:, OBJECT_POS.stop :]
    ):
        fail(
            env,
            "seeds 3 and 4 gave identical object and goal positions",
            "randomise the object start and goal from the seed",
        )
    if env.n_envs > 1 and np.array_equal(obs3[0, OBJECT_POS], obs3[1, OBJECT_POS]):
        fail(
            env,
            "envs 0 and 1 of one batch got the same object position",
            "give each env its own stream, e.g. SeedSequence(seed).spawn(n_envs)",
        )


def _check_seeds_per_env(env: TaskEnv) -> None:
    """With `seeds_per_env`, an episode belongs to its seed, not to its slot."""
    if not env.seeds_per_env or env.n_envs < 2:
        return
    seeds = np.arange(env.n_envs, dtype=np.int64) + 11
    forward, _ = env.reset(seed=seeds)
    backward, _ = env.reset(seed=seeds[::-1].copy())
    if not np.array_equal(forward, backward[::-1]):
        fail(
            env,
            "seeds_per_env is True, but reset(seed=[11, 12, ...]) and the reversed seeds gave "
            "env i different observations from the env that got the same seed",
            "draw env i's episode from SeedSequence(seed[i], spawn_key=(0,)) alone, or set "
            "seeds_per_env = False",
        )


def _check_step(env: TaskEnv) -> None:
    obs, _ = env.reset(seed=5)
    result = env.step(_hold_action(obs))
    if not (isinstance(result, tuple) and len(result) == 5):
        fail(
            env,
            "step() did not return a 5-tuple",
            "return (obs, reward, terminated, truncated, info) as Gymnasium does",
        )
    obs2, reward, terminated, truncated, info = result
    n = env.n_envs
    expect_array(env, obs2, "step() observation", (n, OBS_DIM), dtype_kind="f", finite=True)
    expect_array(env, np.asarray(reward), "reward", (n,), dtype_kind="fi")
    expect_array(env, terminated, "terminated", (n,), dtype_kind="b")
    expect_array(env, truncated, "truncated", (n,), dtype_kind="b")
    for key in ("success", "safety_violation"):
        if key not in info:
            fail(env, f"step() info has no {key!r}", f"put info[{key!r}] (n_envs,) bool")
        expect_array(env, info[key], f"info[{key!r}]", (n,), dtype_kind="b")
    kinds = info.get("violation_kind")
    if not isinstance(kinds, list | tuple) or len(kinds) != n:
        fail(
            env,
            f"info['violation_kind'] is {kinds!r}",
            "put a list of n_envs entries, None or a kind such as 'drop'",
        )
    for flag, kind in zip(info["safety_violation"], list(kinds or [])):
        if bool(flag) != (kind is not None):
            fail(
                env,
                f"safety_violation={flag} but violation_kind={kind!r}",
                "name the kind exactly when safety_violation is True",
            )


def _check_state(env: TaskEnv) -> None:
    obs, _ = env.reset(seed=6)
    state = env.task_state()
    if not isinstance(state, TaskState):
        fail(
            env,
            f"task_state() returned {type(state).__name__}",
            "return a safechem_core.interfaces.TaskState",
        )
    if state.n_envs != env.n_envs:
        fail(env, f"task_state() has {state.n_envs} envs", f"report all {env.n_envs} envs")
    if not np.allclose(state.joint_pos, obs[:, JOINT_POS], atol=1e-9):
        fail(
            env,
            "task_state().joint_pos differs from the observation's joint positions",
            "report the same state in both",
        )
    if not np.allclose(state.object_pos, obs[:, OBJECT_POS], atol=1e-9):
        fail(
            env,
            "task_state().object_pos differs from the observation's object position",
            "report the same state in both",
        )
    expect_array(env, state.grasped, "task_state().grasped", (env.n_envs,), dtype_kind="b")


def _check_mask_reset(env: TaskEnv) -> None:
    if env.n_envs < 2:
        return
    obs, _ = env.reset(seed=7)
    for _ in range(3):
        obs, *_ = env.step(_hold_action(obs) + np.r_[np.full(7, 0.01), 0.0])
    mask = np.zeros(env.n_envs, dtype=bool)
    mask[0] = True
    before = env.task_state()
    obs_after, _ = env.reset(mask=mask)
    after = env.task_state()
    if not np.array_equal(before.joint_pos[1:], after.joint_pos[1:]):
        fail(
            env,
            "reset(mask=[True, False, ...]) changed envs outside the mask",
            "reset only the masked envs",
        )
    if np.array_equal(obs_after[0], obs[0]):
        fail(env, "reset(mask=...) did not reset env 0", "reset the envs where mask is True")


def _check_limits_and_bad_actions(env: TaskEnv) -> None:
    obs, _ = env.reset(seed=8)
    lo, hi = np.asarray(env.action_low), np.asarray(env.action_high)
    wild = np.tile(np.r_[hi[:7] + 1.0, GRIPPER_OPEN_M], (env.n_envs, 1))
    for _ in range(15):
        obs, *_ = env.step(wild)
    q = obs[:, JOINT_POS]
    if np.any(q < lo[:7] - 1e-3) or np.any(q > hi[:7] + 1e-3):
        fail(
            env,
            "joint positions left the limits when targets beyond them were sent",
            "clip joint targets to action_low/high (and keep the joints limited)",
        )
    for bad, what in (
        (np.zeros((env.n_envs, ACTION_DIM - 1)), "a wrongly shaped action"),
        (np.full((env.n_envs, ACTION_DIM), np.nan), "a NaN action"),
    ):
        try:
            env.step(bad)
        except (ValueError, TypeError, ArithmeticError) as exc:
            if not str(exc):
                fail(
                    env,
                    f"{what} raised {type(exc).__name__} with no message",
                    "say which shape/value is wrong and what is expected",
                )
        except Exception as exc:
            from ..errors import SafechemError

            if not isinstance(exc, SafechemError):
                fail(
                    env,
                    f"{what} raised {type(exc).__name__}: {exc}",
                    "raise ValueError or a SafechemError naming the shape/value",
                )
        else:
            fail(env, f"{what} was accepted", "validate actions (shape (n_envs, 8), finite)")


def _check_determinism(make: EnvFactory) -> None:
    runs = []
    for _ in range(2):
        env = make()
        try:
            obs, _ = env.reset(seed=11)
            rng = np.random.default_rng(0)
            for _ in range(5):
                act = _hold_action(obs)
                act[:, :7] += rng.normal(0.0, 0.02, size=(env.n_envs, 7))
                obs, *_ = env.step(act)
            runs.append(obs)
        finally:
            env.close()
    if not np.array_equal(runs[0], runs[1]):
        fail(
            env,
            "the same seed and actions gave different observations after 5 steps",
            "keep stepping deterministic (no wall-clock or global RNG in the physics)",
        )


def check_simulator(make: EnvFactory) -> None:
    """Run every simulator check on envs built by `make()` (a zero-argument factory).

    Use ``n_envs >= 2`` so that batching and masked resets are checked.
    """
    env = make()
    try:
        _check_attributes(env)
        obs3 = _check_reset(env)
        _check_seeding(make, env, obs3)
        _check_seeds_per_env(env)
        _check_step(env)
        _check_state(env)
        _check_mask_reset(env)
        _check_limits_and_bad_actions(env)
    finally:
        env.close()
    _check_determinism(make)
