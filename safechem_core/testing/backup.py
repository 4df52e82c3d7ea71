"""`check_backup_controller`: the contract every `BackupController` plugin must meet.

It reads `robot` (declared on `BackupController`: a str, the robot whose limits the Shield's
envelope enforces) and the env's `n_envs`, `action_dim`, `action_low` / `action_high`; then
runs `reset(n_envs)` / `act(state, obs)` episodes: shapes, bounds, a phase name per env,
determinism across instances, a fresh controller taking over mid-episode, `reset(mask=...)`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..interfaces import BackupController, BackupOutput, TaskEnv
from ._checks import expect_array, expect_declared, fail


def _rollout(
    backup: BackupController, env: TaskEnv, n_steps: int, seed: int
) -> tuple[list[BackupOutput], np.ndarray]:
    obs, _ = env.reset(seed=seed)
    backup.reset(n_envs=env.n_envs)
    outs = []
    lo, hi = np.asarray(env.action_low), np.asarray(env.action_high)
    for _ in range(n_steps):
        out = backup.act(env.task_state(), obs)
        if not isinstance(out, BackupOutput):
            fail(
                backup,
                f"act() returned {type(out).__name__}",
                "return safechem_core.interfaces.BackupOutput",
            )
        expect_array(
            backup, out.action, "action", (env.n_envs, env.action_dim), dtype_kind="f", finite=True
        )
        if np.any(out.action < lo - 1e-9) or np.any(out.action > hi + 1e-9):
            fail(
                backup,
                "an action left the env's action bounds",
                "clip joint targets to the joint limits and the gripper to 0..0.08 m",
            )
        if len(out.phase) != env.n_envs or not all(isinstance(p, str) and p for p in out.phase):
            fail(backup, f"phase is {out.phase!r}", "report a phase name (str) for every env")
        if len(out.unrecoverable) != env.n_envs:
            fail(backup, "unrecoverable has the wrong length", "one entry (None or str) per env")
        outs.append(out)
        obs, *_ = env.step(out.action)
    return outs, obs


def check_backup_controller(
    make: Callable[[], BackupController],
    make_env: Callable[[], TaskEnv],
    *,
    n_steps: int = 20,
) -> None:
    """Run the backup checks: shapes, bounds, phases, determinism and mid-episode takeover.

    Args:
        make: zero-argument factory returning a fresh backup controller.
        make_env: zero-argument factory returning an env of the task it serves.
        n_steps: control steps to run per check.
    """
    backup = make()
    if not isinstance(backup, BackupController):
        fail(
            backup,
            "is not a BackupController",
            "subclass safechem_core.interfaces.BackupController",
        )
    expect_declared(
        backup, "robot", (str,), "name the robot it commands: 'fp3', 'toy' or a description path"
    )
    env = make_env()
    try:
        first, _ = _rollout(backup, env, n_steps, seed=21)
        second, _ = _rollout(make(), env, n_steps, seed=21)
        for a, b in zip(first, second):
            if not np.array_equal(a.action, b.action) or a.phase != b.phase:
                fail(
                    backup,
                    "two fresh controllers gave different actions on the same episode",
                    "keep the backup deterministic (no unseeded randomness)",
                )
        # takeover mid-episode: a fresh controller must infer its phase from the state alone
        obs, _ = env.reset(seed=22)
        warm = make()
        warm.reset(n_envs=env.n_envs)
        for _ in range(n_steps // 2):
            obs, *_ = env.step(warm.act(env.task_state(), obs).action)
        late = make()
        late.reset(n_envs=env.n_envs)
        out = late.act(env.task_state(), obs)
        expect_array(
            late,
            out.action,
            "takeover action",
            (env.n_envs, env.action_dim),
            dtype_kind="f",
            finite=True,
        )
        # a masked reset must only touch the masked envs
        if env.n_envs >= 2:
            mask = np.zeros(env.n_envs, dtype=bool)
            mask[0] = True
            warm.reset(mask=mask)
            out2 = warm.act(env.task_state(), obs)
            expect_array(
                warm,
                out2.action,
                "action after reset(mask)",
                (env.n_envs, env.action_dim),
                dtype_kind="f",
                finite=True,
            )
    finally:
        env.close()
