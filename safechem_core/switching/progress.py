"""The registered ``progress`` switcher: hand over when the task stops making progress.

The failure the insertion runs show is a stall, not a disagreement: the ensemble agrees on an
action that goes nowhere. This switcher reads the task potential from the observation
(`safechem_core.progress.task_potential`: TCP to object plus object to goal, m) and fires when
the progress ratchet (`safechem_core.progress`) has recorded no progress for `stall_s` seconds.
It ignores sigma2 (it validates its shape like any switcher) and is the issue's "progress
timeout" baseline; combined with the peak-window switcher (``any-of``) it covers both failures.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from ..interfaces import SwitchDecision, Switcher
from ..layout import CONTROL_DT_S, OBS_DIM
from ..progress import ProgressRatchet, task_potential
from ..schemas import ProgressSwitcherConfig
from ._batch import BatchState, quiet_decision


def stall_steps(stall_s: float) -> int:
    """Control steps (50 Hz) in `stall_s` seconds, rounded up, at least 1."""
    # the tolerance keeps 3.0 s at 150 steps, not 151, despite 3.0 / 0.02 = 150.00000000000003
    return max(1, math.ceil(stall_s / CONTROL_DT_S - 1e-9))


class ProgressSwitcher(Switcher):
    """Fires when an env's task potential has made no progress for `stall_s` seconds.

    Step t of an episode makes progress when its potential is at least `min_progress_m` below
    the episode's record (the first step always does; a NaN potential never does). With
    ``stalled[t]`` the steps since the last progress step, the step's vote is
    ``stalled[t] >= stall_steps`` (``stall_s`` at 50 Hz) and the decision's `score` is
    ``stalled[t] / stall_steps``. `flagged` and `counts` are all False / 0: no component is
    to blame. With `latch` (the default) an env stays switched until its reset.

    Args:
        config: the validated settings (default: `ProgressSwitcherConfig()`).
    """

    needs_obs = True

    def __init__(self, config: ProgressSwitcherConfig | None = None) -> None:
        self.config = config if config is not None else ProgressSwitcherConfig()
        self.latch = self.config.latch
        self.stall_steps = stall_steps(self.config.stall_s)
        self._state = BatchState("ProgressSwitcher", self.config.latch)
        self._ratchet: ProgressRatchet | None = None

    @property
    def n_envs(self) -> int | None:
        return self._state.n_envs

    @property
    def switch_step(self) -> np.ndarray:
        """`(n_envs,)` int: the step (0-based, since the env's reset) of its first switch, -1."""
        return self._state.switch_step.copy()

    @property
    def switched(self) -> np.ndarray:
        return self._state.switched.copy()

    def __repr__(self) -> str:
        c = self.config
        return (
            f"ProgressSwitcher(stall_s={c.stall_s}, min_progress_m={c.min_progress_m}, "
            f"latch={c.latch})"
        )

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Forget all envs (setting the batch size to `n_envs` if given), or those in `mask`."""
        m = self._state.reset(n_envs, mask)
        if m is None:
            self._ratchet = None  # sized at the next update
        elif self._ratchet is not None:
            self._ratchet.clear(m)

    def update(
        self, sigma2: np.ndarray, theta: np.ndarray, obs: np.ndarray | None = None
    ) -> SwitchDecision:
        """Advance every env by one step.

        Args:
            sigma2: `(n_envs, A)` variances (shape checked, values unused).
            theta: `(A,)` thresholds (shape checked, values unused).
            obs: `(n_envs, 29)` the step's observation (required).
        """
        n, a = self._state.check_step(sigma2, theta)
        if obs is None:
            raise ConfigError(
                "ProgressSwitcher.update() needs the observation (obs=...), it reads task "
                "progress from it. Fix: call switcher.decide(sigma2, theta, obs) or pass obs."
            )
        o = np.asarray(obs, dtype=np.float64)
        if o.shape != (n, OBS_DIM):
            raise ConfigError(
                f"ProgressSwitcher: obs must have shape ({n}, {OBS_DIM}) (one observation per "
                f"env of sigma2); got shape {o.shape}. Fix: pass the step's observation array."
            )
        if self._ratchet is None:
            self._ratchet = ProgressRatchet(n, self.config.min_progress_m)
        stalled = self._ratchet.push(task_potential(o))
        now = stalled >= self.stall_steps
        switch = self._state.vote(now)
        return quiet_decision(n, a, switch, stalled / float(self.stall_steps))
