"""Sliding-window crossing counts: a ring buffer of bits plus running counts (O(A) per step)."""

from __future__ import annotations

import numpy as np


class CrossingWindow:
    """Counts, per env and component, the crossings among the last `window + 1` steps.

    The buffer holds the crossing bits of the current step and the `window` before it; a slot
    that has not been written since the env's start holds False, so steps before the episode's
    start count as below threshold (paper Eq. 7 with j < start dropped). Every env writes the
    same slot at a given call, so a per-env restart only has to clear that env's bits.

    Args:
        window: w, the window holds w + 1 steps (w >= 0).
        n_envs: number of environments.
        n_components: A, the monitored components.
    """

    def __init__(self, window: int, n_envs: int, n_components: int) -> None:
        self.length = int(window) + 1
        self.n_envs = int(n_envs)
        self.n_components = int(n_components)
        self._bits = np.zeros((self.length, self.n_envs, self.n_components), dtype=bool)
        self._counts = np.zeros((self.n_envs, self.n_components), dtype=np.int64)
        self._head = 0

    @property
    def counts(self) -> np.ndarray:
        """`(n_envs, A)` int64 crossings in the window ending at the last pushed step (a view)."""
        return self._counts

    def push(self, crossed: np.ndarray) -> np.ndarray:
        """Add one step's `(n_envs, A)` bool crossings; returns the updated counts (a view)."""
        slot = self._bits[self._head]
        self._counts -= slot  # the step that leaves the window
        self._counts += crossed
        slot[...] = crossed
        self._head = (self._head + 1) % self.length
        return self._counts

    def clear(self, mask: np.ndarray | None = None) -> None:
        """Forget the history of every env, or of the envs where `mask` `(n_envs,)` is True."""
        if mask is None:
            self._bits[...] = False
            self._counts[...] = 0
        else:
            self._bits[:, mask] = False
            self._counts[mask] = 0
