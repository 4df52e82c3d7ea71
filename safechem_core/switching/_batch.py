"""Per-env bookkeeping the progress and combining switchers share: batch size, resets, latch.

`PeakWindowSwitcher` keeps its own (it predates this and its tests pin its messages); the rules
are the same: `reset(n_envs)` sets the batch size, `reset(mask=m)` restarts the envs in `m`,
`switch_step` is each env's first switching step since its reset (-1 if none).
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..interfaces import SwitchDecision


class BatchState:
    """The latch, first-switch step and step counter of `n_envs` environments.

    Args:
        owner: the switcher's name, for error messages.
        latch: stay switched until the env's reset.
    """

    def __init__(self, owner: str, latch: bool) -> None:
        self.owner = owner
        self.latch = bool(latch)
        self.ready = False
        self.n_envs: int | None = None
        self.switched = np.zeros(0, dtype=bool)
        self.switch_step = np.zeros(0, dtype=np.int64)
        self.steps = np.zeros(0, dtype=np.int64)

    def reset(self, n_envs: int | None, mask: np.ndarray | None) -> np.ndarray | None:
        """Apply a reset; returns the validated mask (None for a full reset)."""
        if n_envs is not None and (int(n_envs) != n_envs or int(n_envs) < 1):
            raise ConfigError(f"reset(n_envs={n_envs!r}): n_envs must be an integer >= 1")
        if mask is None:
            self.ready = True
            self.n_envs = int(n_envs) if n_envs is not None else self.n_envs
            self.allocate(self.n_envs or 0)
            return None
        if not self.ready or self.n_envs is None:
            raise ConfigError(
                f"{self.owner}: reset(mask=...) before the batch size is known. Fix: call "
                "reset(n_envs) first; a mask then restarts only the selected envs."
            )
        if n_envs is not None and int(n_envs) != self.n_envs:
            raise ConfigError(
                f"{self.owner}: reset(n_envs={n_envs}, mask=...) but the switcher has "
                f"{self.n_envs} envs. Fix: call reset(n_envs) without a mask."
            )
        m = np.asarray(mask)
        if m.dtype != np.bool_ or m.shape != (self.n_envs,):
            raise ConfigError(
                f"{self.owner}: reset mask must be a bool array of shape ({self.n_envs},); got "
                f"dtype {m.dtype} and shape {m.shape}. Fix: pass e.g. terminated | truncated."
            )
        self.switched[m] = False
        self.switch_step[m] = -1
        self.steps[m] = 0
        return m

    def allocate(self, n: int) -> None:
        self.switched = np.zeros(n, dtype=bool)
        self.switch_step = np.full(n, -1, dtype=np.int64)
        self.steps = np.zeros(n, dtype=np.int64)

    def check_step(self, sigma2: np.ndarray, theta: np.ndarray) -> tuple[int, int]:
        """Validate one step's `sigma2` `(n_envs, A)` and `theta` `(A,)`; returns (n, A)."""
        if not self.ready:
            raise ConfigError(
                f"{self.owner}: update() called before reset(). Fix: call reset(n_envs) at "
                "the start of the episodes."
            )
        s = np.shape(sigma2)
        if len(s) != 2:
            raise ConfigError(
                f"{self.owner}: sigma2 must have shape (n_envs, A); got shape {s}. Fix: for "
                "one env pass sigma2[None, :]."
            )
        n, a = int(s[0]), int(s[1])
        if self.n_envs is None:
            self.n_envs = n
            self.allocate(n)
        elif n != self.n_envs:
            raise ConfigError(
                f"{self.owner}: sigma2 has {n} envs but the switcher was reset for "
                f"{self.n_envs}. Fix: call reset(n_envs={n}) when the batch size changes."
            )
        if np.shape(theta) != (a,):
            raise ConfigError(
                f"{self.owner}: theta must have shape ({a},) (one threshold per component of "
                f"sigma2); got shape {np.shape(theta)}. Fix: pass Thresholds.theta_for(q)."
            )
        return n, a

    def vote(self, now: np.ndarray) -> np.ndarray:
        """Record this step's un-latched vote `(n_envs,)`; returns the (latched) switch."""
        first = now & (self.switch_step < 0)
        self.switch_step[first] = self.steps[first]
        self.switched = (self.switched | now) if self.latch else now.copy()
        self.steps += 1
        return self.switched.copy()


def quiet_decision(n: int, a: int, switch: np.ndarray, score: np.ndarray) -> SwitchDecision:
    """A decision with no per-component flags (a switcher that does not count crossings)."""
    return SwitchDecision(
        flagged=np.zeros((n, a), dtype=bool),
        counts=np.zeros((n, a), dtype=np.int64),
        switch=switch,
        score=score,
    )
