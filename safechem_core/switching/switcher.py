"""The registered ``peak-window`` switcher: the paper's sliding-window peak detector (Eq. 7)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..errors import ConfigError
from ..interfaces import SwitchDecision, Switcher
from ..schemas import SwitcherConfig
from ..settings import settings_model
from .window import CrossingWindow


class PeakWindowSwitcher(Switcher):
    """Hands over when at least `min_components` components are flagged at the same step.

    Component i of env e is flagged at step t when
    ``D[i, t] = #{j in [t - window, t] : sigma2[e, i, j] >= theta[i]} >= n_peaks``; steps before
    the episode's start count as below threshold, and so do its first `burn_in` steps. A NaN
    variance counts as a crossing: unknown uncertainty is not certainty. With `latch=True` (the
    default) an env that switched stays switched until it is reset. Work per step is O(A) per
    env (ring buffer + running counts).

    The decision's `score` is the `min_components`-th largest window count over the
    components divided by `n_peaks`: at least `min_components` components are flagged exactly
    when it is >= 1.

    The settings are `SwitcherConfig`'s (their meaning, bounds and the paper's values are its
    field descriptions): `window` (w: the window holds w + 1 steps), `n_peaks`,
    `min_components`, `latch` (stay switched until `reset`) and `burn_in` (steps at the start
    of each episode whose sigma2 counts as below threshold, NaN included: the members start
    from a zero recurrent state and disagree most at the first steps; a non-finite variance
    is still a fault for the Shield).

    Args:
        config: the validated settings (default: `SwitcherConfig()`, the paper's).
        **fields: instead of `config`, its fields by name (``PeakWindowSwitcher(window=9)``),
            validated into a `SwitcherConfig`; the defaults are the model's.

    Raises:
        ConfigError: `config` is not a `SwitcherConfig`, both are given, or a field is invalid.
    """

    grid_settings: ClassVar[tuple[str, ...]] = ("window", "n_peaks")

    def __init__(self, config: SwitcherConfig | None = None, **fields: Any) -> None:
        self.config: SwitcherConfig = settings_model(
            SwitcherConfig, config, fields, "PeakWindowSwitcher"
        )
        self.latch = self.config.latch
        self._ready = False
        self._n_envs: int | None = None
        self._win: CrossingWindow | None = None
        self._switched = np.zeros(0, dtype=bool)
        self._switch_step = np.zeros(0, dtype=np.int64)
        self._steps = np.zeros(0, dtype=np.int64)

    @classmethod
    def from_config(cls, cfg: SwitcherConfig) -> PeakWindowSwitcher:
        """The same as ``PeakWindowSwitcher(cfg)``; kept because the core's registration
        (`safechem_core.builtin`) still names it as the factory."""
        return cls(cfg)

    # ------------------------------------------------------------------ settings and state

    @property
    def window(self) -> int:
        return self.config.window

    @property
    def n_peaks(self) -> int:
        return self.config.n_peaks

    @property
    def min_components(self) -> int:
        return self.config.min_components

    @property
    def burn_in(self) -> int:
        return self.config.burn_in

    @property
    def n_envs(self) -> int | None:
        """The batch size, or None until the first `reset(n_envs)` / `update`."""
        return self._n_envs

    @property
    def switch_step(self) -> np.ndarray:
        """`(n_envs,)` int: the step (0-based, since the env's reset) of its first switch, -1."""
        return self._switch_step.copy()

    @property
    def switched(self) -> np.ndarray:
        """`(n_envs,)` bool: the `switch` of the last update (latched if `latch`)."""
        return self._switched.copy()

    @property
    def steps(self) -> np.ndarray:
        """`(n_envs,)` int: updates since each env's last reset."""
        return self._steps.copy()

    def __repr__(self) -> str:
        c = self.config
        return (
            f"PeakWindowSwitcher(window={c.window}, n_peaks={c.n_peaks}, "
            f"min_components={c.min_components}, latch={c.latch}, burn_in={c.burn_in})"
        )

    # ------------------------------------------------------------------ the state machine

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Forget all envs (setting the batch size to `n_envs` if given), or those in `mask`.

        Without `n_envs` a full reset keeps the previous batch size, or takes it from the first
        `update` if there is none yet. `mask` is a bool `(n_envs,)` array.
        """
        if n_envs is not None and (int(n_envs) != n_envs or int(n_envs) < 1):
            raise ConfigError(f"reset(n_envs={n_envs!r}): n_envs must be an integer >= 1")
        if mask is not None:
            self._reset_mask(mask, n_envs)
            return
        self._ready = True
        self._win = None  # the number of components is taken from the next update
        self._n_envs = int(n_envs) if n_envs is not None else self._n_envs
        self._allocate(self._n_envs or 0)

    def _reset_mask(self, mask: Any, n_envs: int | None) -> None:
        if not self._ready or self._n_envs is None:
            raise ConfigError(
                "reset(mask=...) before the batch size is known. Fix: call reset(n_envs) "
                "first; a mask then restarts only the selected envs."
            )
        if n_envs is not None and int(n_envs) != self._n_envs:
            raise ConfigError(
                f"reset(n_envs={n_envs}, mask=...) but the switcher has {self._n_envs} envs; a "
                "mask cannot change the batch size. Fix: call reset(n_envs) without a mask."
            )
        m = np.asarray(mask)
        if m.dtype != np.bool_ or m.shape != (self._n_envs,):
            raise ConfigError(
                f"reset mask must be a bool array of shape ({self._n_envs},); got dtype "
                f"{m.dtype} and shape {m.shape}. Fix: pass e.g. terminated | truncated."
            )
        if self._win is not None:
            self._win.clear(m)
        self._switched[m] = False
        self._switch_step[m] = -1
        self._steps[m] = 0

    def _allocate(self, n: int) -> None:
        self._switched = np.zeros(n, dtype=bool)
        self._switch_step = np.full(n, -1, dtype=np.int64)
        self._steps = np.zeros(n, dtype=np.int64)

    def update(self, sigma2: np.ndarray, theta: np.ndarray) -> SwitchDecision:
        """Advance every env by one step.

        Args:
            sigma2: `(n_envs, A)` ensemble variance of the monitored components.
            theta: `(A,)` thresholds (e.g. `Thresholds.theta_for(q)`).

        Returns:
            `SwitchDecision` with `flagged` `(n_envs, A)` bool, `counts` `(n_envs, A)` int64,
            `switch` `(n_envs,)` bool and `score` `(n_envs,)` float64.
        """
        if not self._ready:
            raise ConfigError(
                "update() called before reset(). Fix: call reset(n_envs) at the start of the "
                "episodes."
            )
        s = np.asarray(sigma2, dtype=np.float64)
        if s.ndim != 2:
            raise ConfigError(
                f"sigma2 must have shape (n_envs, A); got shape {s.shape}. Fix: for one env "
                "pass sigma2[None, :]."
            )
        n, a = s.shape
        if self._n_envs is None:
            self._n_envs = n
            self._allocate(n)
        elif n != self._n_envs:
            raise ConfigError(
                f"sigma2 has {n} envs but the switcher was reset for {self._n_envs}. Fix: "
                f"call reset(n_envs={n}) when the batch size changes."
            )
        if self._win is None:
            if self.min_components > a:
                raise ConfigError(
                    f"min_components={self.min_components} but only {a} components are "
                    "monitored, so the switch could never fire. Fix: lower min_components or "
                    "monitor more components."
                )
            self._win = CrossingWindow(self.config.window, n, a)
        elif a != self._win.n_components:
            raise ConfigError(
                f"sigma2 has {a} components but earlier steps had {self._win.n_components}. "
                "Fix: keep the monitored components fixed within an episode (reset to change)."
            )
        th = np.asarray(theta, dtype=np.float64)
        if th.shape != (a,):
            raise ConfigError(
                f"theta must have shape ({a},) (one threshold per component of sigma2); got "
                f"shape {th.shape}. Fix: pass Thresholds.theta_for(q) for the same components."
            )
        if np.isnan(th).any():
            raise ConfigError(f"theta contains NaN ({th.tolist()}). Fix: recalibrate.")
        # ~(s < theta) is True where s >= theta and where s is NaN (conservative)
        crossed = ~(s < th)
        if self.config.burn_in:
            crossed[self._steps < self.config.burn_in] = False
        counts = self._win.push(crossed)
        flagged = counts >= self.n_peaks
        now = flagged.sum(axis=1) >= self.min_components  # (count_nonzero(axis) is slower)
        # the k-th largest count reaches n_peaks exactly when k components are flagged
        kth = np.partition(counts, a - self.min_components, axis=1)[:, a - self.min_components]
        score = kth / float(self.n_peaks)
        if now.any():
            first = now & (self._switch_step < 0)
            self._switch_step[first] = self._steps[first]
        if self.latch:
            self._switched |= now
        else:
            self._switched = now
        self._steps += 1
        return SwitchDecision(
            flagged=flagged, counts=counts.copy(), switch=self._switched.copy(), score=score
        )
