"""The per-step ``states`` rows of demos and rollouts (columns `safechem_core.demos.STATE_COLUMNS`).

A row is the simulator's state before the step's action: episode seed, env index, control step,
joint_pos 7, joint_vel 7, finger_pos 2, object_pos 3, object_quat 4 (w, x, y, z), object_linvel 3,
object_angvel 3 and the action the simulator executed 8 (40 columns).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..demos import STATE_COLUMNS, STATE_DIM

#: the columns that are not `TaskState` attributes: given by the recorder
_GIVEN = ("episode_seed", "env_index", "executed_action")


def state_rows(
    state: Any, executed_action: np.ndarray, episode_seed: np.ndarray, env_index: np.ndarray
) -> np.ndarray:
    """`(n_envs, 40)` rows of `STATE_COLUMNS` for a `TaskState` batch.

    Args:
        state: the `TaskState` before the step (its fields named in `STATE_COLUMNS` are read).
        executed_action: `(n_envs, 8)` the action the simulator executes this step.
        episode_seed: `(n_envs,)` each env's episode seed; env_index: `(n_envs,)` its slot.
    """
    n = state.n_envs
    given = dict(zip(_GIVEN, (episode_seed, env_index, executed_action)))
    cols = []
    for key, width in STATE_COLUMNS:
        value = given[key] if key in given else getattr(state, key)
        cols.append(np.asarray(value, dtype=np.float64).reshape(n, width))
    return np.concatenate(cols, axis=1)


def state_columns() -> list[list[Any]]:
    """`STATE_COLUMNS` as JSON (``[[name, width], ...]``), as files record it in env_args."""
    return [[name, width] for name, width in STATE_COLUMNS]


__all__ = ["STATE_DIM", "state_columns", "state_rows"]
