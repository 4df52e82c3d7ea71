"""Task progress visible in the observation, shared by the `progress` switcher and the metrics.

The potential of a step is the distance the task still has to cover, read from the 29-D
observation alone (no privileged state): TCP to object plus object to goal (m). Progress is a
ratchet: step t makes progress when its potential is at least `min_progress_m` below the last
recorded one, which then becomes the record. A task that "stalls" makes no progress for a while;
the detector metrics define a timeout's failure event as its last step with progress.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError
from .layout import GOAL_POS, OBJECT_POS, OBS_DIM, TCP_POS

#: progress smaller than this is noise (m): the finger/object jitter of a held grasp is < 1 mm
DEFAULT_MIN_PROGRESS_M = 0.005


def task_potential(obs: np.ndarray) -> np.ndarray:
    """`(..., 29)` observations -> `(...)` potential (m): |tcp - object| + |object - goal|."""
    o = np.asarray(obs, dtype=np.float64)
    if o.shape[-1:] != (OBS_DIM,):
        raise ConfigError(
            f"observations must end in the {OBS_DIM}-D layout; got shape {o.shape}. Fix: pass "
            "the simulator's observation array."
        )
    reach = np.linalg.norm(o[..., TCP_POS] - o[..., OBJECT_POS], axis=-1)
    carry = np.linalg.norm(o[..., OBJECT_POS] - o[..., GOAL_POS], axis=-1)
    out: np.ndarray = reach + carry
    return out


def progress_steps(potential: np.ndarray, min_progress_m: float) -> np.ndarray:
    """`(T,)` potential -> `(T,)` bool: the steps that made progress (step 0 counts as one).

    A NaN potential never makes progress and leaves the record unchanged.
    """
    if min_progress_m < 0:
        raise ConfigError(f"min_progress_m={min_progress_m} must be >= 0")
    p = np.asarray(potential, dtype=np.float64)
    out = np.zeros(p.shape[0], dtype=bool)
    if p.shape[0] == 0:
        return out
    record = p[0]
    out[0] = True
    for t in range(1, p.shape[0]):
        if p[t] <= record - min_progress_m or (np.isnan(record) and np.isfinite(p[t])):
            record = p[t]
            out[t] = True
    return out


def last_progress_step(potential: np.ndarray, min_progress_m: float) -> int:
    """The last step of `potential` `(T,)` that made progress (0 when only the first did)."""
    steps = np.flatnonzero(progress_steps(potential, min_progress_m))
    return int(steps[-1]) if steps.size else 0


class ProgressRatchet:
    """`progress_steps` online, batched over envs: the steps since each env's last progress.

    `push(potential (n_envs,))` advances every env by one step and returns `(n_envs,)` int:
    0 at a step that made progress (an env's first step after `clear` always does), else the
    steps since its last progress step. The same rules as `progress_steps` (tested equal).
    """

    def __init__(self, n_envs: int, min_progress_m: float) -> None:
        if min_progress_m < 0:
            raise ConfigError(f"min_progress_m={min_progress_m} must be >= 0")
        self.min_progress_m = float(min_progress_m)
        self._record = np.full(int(n_envs), np.nan)
        self._since = np.zeros(int(n_envs), dtype=np.int64)
        self._fresh = np.ones(int(n_envs), dtype=bool)

    @property
    def n_envs(self) -> int:
        return int(self._record.size)

    def clear(self, mask: np.ndarray | None = None) -> None:
        """Start every env afresh, or the envs where `mask` `(n_envs,)` is True."""
        m = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self._record[m] = np.nan
        self._since[m] = 0
        self._fresh[m] = True

    def push(self, potential: np.ndarray) -> np.ndarray:
        """One step's `(n_envs,)` potential (m) -> `(n_envs,)` steps since the last progress."""
        p = np.asarray(potential, dtype=np.float64)
        rec = self._record
        # NaN compares False, so a NaN potential never makes progress; a NaN record (the
        # first step's potential was NaN) is replaced by the first finite one
        better = (p <= rec - self.min_progress_m) | (np.isnan(rec) & np.isfinite(p))
        made = self._fresh | better
        self._record = np.where(made, p, rec)
        self._since = np.where(made, 0, self._since + 1)
        self._fresh[:] = False
        out: np.ndarray = self._since.copy()
        return out
