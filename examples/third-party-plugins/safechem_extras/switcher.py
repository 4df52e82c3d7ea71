"""The ``hysteresis`` switcher: flags that need a run of crossings to set and a run of quiet
steps to clear.

Per env and component: ``over`` counts the crossings (sigma2 >= theta, NaN included: unknown
uncertainty is not certainty) in a row up to this step, ``under`` the steps below theta in a
row. A component becomes flagged when ``over`` reaches `enter_steps` and stays flagged until
``under`` reaches `exit_steps`. The env's vote at a step is "at least `min_components`
components flagged"; with `latch` an env that voted stays switched until its reset.

The decision's `counts` is ``over``; its `score` is the `min_components`-th largest of the
components' levels (1 for a flagged component, ``over / enter_steps`` < 1 otherwise), so the
vote is exactly ``score >= 1``.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from safechem_core.errors import ConfigError
from safechem_core.interfaces import SwitchDecision, Switcher

from .config import HysteresisConfig


class HysteresisSwitcher(Switcher):
    """Switch when `min_components` components are flagged (see the module docstring).

    Args:
        config: the validated settings (default: `HysteresisConfig()`).
    """

    #: the settings `calibrate --grid` searches (values from the config's grid.values)
    grid_settings: ClassVar[tuple[str, ...]] = ("enter_steps", "exit_steps")

    def __init__(self, config: HysteresisConfig | None = None) -> None:
        self.config = config if config is not None else HysteresisConfig()
        self._n_envs: int | None = None
        self._over = self._under = np.zeros((0, 0), dtype=np.int64)
        self._flagged = np.zeros((0, 0), dtype=bool)
        self._switched = np.zeros(0, dtype=bool)

    @property
    def latch(self) -> bool:
        """Stay switched until reset (the Shield hands control back only when False)."""
        return self.config.latch

    @property
    def min_components(self) -> int:
        return self.config.min_components

    def __repr__(self) -> str:
        return f"HysteresisSwitcher({self.config!r})"

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Forget every env (setting the batch size to `n_envs`), or only those in `mask`."""
        if mask is None:
            if n_envs is not None and (int(n_envs) != n_envs or n_envs < 1):
                raise ConfigError(f"reset(n_envs={n_envs!r}): n_envs must be an integer >= 1")
            self._n_envs = int(n_envs) if n_envs is not None else self._n_envs
            self._over = self._under = np.zeros((0, 0), dtype=np.int64)  # sized at update
            self._switched = np.zeros(self._n_envs or 0, dtype=bool)
            return
        m = np.asarray(mask)
        if self._n_envs is None or m.dtype != np.bool_ or m.shape != (self._n_envs,):
            raise ConfigError(
                f"reset(mask=...) needs a bool array of shape ({self._n_envs},) after "
                f"reset(n_envs); got dtype {m.dtype}, shape {m.shape}. Fix: call reset(n_envs) "
                "first, then pass e.g. terminated | truncated."
            )
        self._switched[m] = False
        if self._over.size:
            self._over[m] = 0
            self._under[m] = 0
            self._flagged[m] = False

    def update(self, sigma2: np.ndarray, theta: np.ndarray) -> SwitchDecision:
        """Advance every env one step: `sigma2` `(n_envs, A)`, `theta` `(A,)`."""
        s = self._checked(sigma2, theta)
        n, a = s.shape
        if self._over.shape != (n, a):
            self._over = np.zeros((n, a), dtype=np.int64)
            self._under = np.zeros((n, a), dtype=np.int64)
            self._flagged = np.zeros((n, a), dtype=bool)
        crossed = ~(s < np.asarray(theta, dtype=np.float64))  # NaN counts as a crossing
        self._over = np.where(crossed, self._over + 1, 0)
        self._under = np.where(crossed, 0, self._under + 1)
        cfg = self.config
        self._flagged = (self._flagged | (self._over >= cfg.enter_steps)) & (
            self._under < cfg.exit_steps
        )
        level = np.where(self._flagged, 1.0, self._over / cfg.enter_steps)
        score = -np.partition(-level, cfg.min_components - 1, axis=1)[:, cfg.min_components - 1]
        vote = score >= 1.0
        self._switched = (self._switched | vote) if cfg.latch else vote
        return SwitchDecision(
            flagged=self._flagged.copy(),
            counts=self._over.copy(),
            switch=self._switched.copy(),
            score=score,
        )

    def _checked(self, sigma2: np.ndarray, theta: np.ndarray) -> np.ndarray:
        if self._n_envs is None:
            raise ConfigError("update() before reset(n_envs). Fix: call reset(n_envs) first.")
        s = np.asarray(sigma2, dtype=np.float64)
        th = np.asarray(theta, dtype=np.float64)
        if s.ndim != 2 or s.shape[0] != self._n_envs or th.shape != (s.shape[-1],):
            raise ConfigError(
                f"sigma2 has shape {s.shape} and theta {th.shape}; after reset(n_envs="
                f"{self._n_envs}) expected ({self._n_envs}, A) and (A,). Fix: one row per env, "
                "one threshold per column."
            )
        if self.config.min_components > s.shape[1]:
            raise ConfigError(
                f"min_components={self.config.min_components} but only {s.shape[1]} "
                "components are monitored, so the switch could never fire. Fix: lower "
                "min_components."
            )
        return s
