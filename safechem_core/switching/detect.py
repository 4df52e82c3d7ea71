"""Offline detection over saved rollouts (calibration grid searches), on the online switcher."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..schemas import SwitcherConfig
from .switcher import PeakWindowSwitcher


@dataclass(frozen=True)
class Detection:
    """What `detect` found.

    Attributes:
        first_switch: the first step that switched, -1 if none: an int for one episode
            `(T, A)`, `(E,)` int for a batch `(E, T, A)`.
        flagged: `(T, A)` / `(E, T, A)` bool, D[i, t] per step.
        counts: `(T, A)` / `(E, T, A)` int, crossings inside each step's window.
        switch: `(T,)` / `(E, T)` bool, the switcher's verdict per step.
        score: `(T,)` / `(E, T)` float, the switcher's score per step (`SwitchDecision.score`;
            0 outside an episode's length); an episode's detection statistic is its maximum.
    """

    first_switch: int | np.ndarray
    flagged: np.ndarray
    counts: np.ndarray
    switch: np.ndarray
    score: np.ndarray


def detect(
    sigma2: np.ndarray,
    theta: np.ndarray,
    config: SwitcherConfig | None = None,
    *,
    lengths: np.ndarray | None = None,
    **settings: Any,
) -> Detection:
    """Run `PeakWindowSwitcher` over whole episodes.

    Args:
        sigma2: `(T, A)` one episode or `(E, T, A)` a batch (one vectorised update per step).
        theta: `(A,)` thresholds.
        config: the switcher's settings; or instead `settings` by name (``window=9``,
            ``n_peaks``, ``min_components``, ``latch``, ``burn_in``: `SwitcherConfig`'s fields
            and defaults).
        lengths: `(E,)` true episode lengths of a padded batch; steps at or after an episode's
            length are not part of it (flags, counts and switch are False / 0 there).

    Returns:
        A `Detection`.
    """
    s = np.asarray(sigma2, dtype=np.float64)
    single = s.ndim == 2
    if single:
        s = s[None]
    if s.ndim != 3:
        raise ConfigError(f"sigma2 must have shape (T, A) or (E, T, A); got {np.shape(sigma2)}")
    n_ep, horizon, n_comp = s.shape
    sw = PeakWindowSwitcher(config, **settings)
    sw.reset(n_ep)
    flagged = np.zeros((n_ep, horizon, n_comp), dtype=bool)
    counts = np.zeros((n_ep, horizon, n_comp), dtype=np.int64)
    switch = np.zeros((n_ep, horizon), dtype=bool)
    score = np.zeros((n_ep, horizon), dtype=np.float64)
    for t in range(horizon):
        d = sw.update(s[:, t], theta)
        flagged[:, t], counts[:, t], switch[:, t] = d.flagged, d.counts, d.switch
        assert d.score is not None
        score[:, t] = d.score
    first = sw.switch_step
    if lengths is not None:
        ln = np.asarray(lengths)
        if ln.shape != (n_ep,) or ln.dtype.kind not in "iu" or (ln < 0).any():
            raise ConfigError(
                f"lengths must be {n_ep} non-negative integers (one per episode); got "
                f"{ln.dtype} of shape {ln.shape}"
            )
        outside = np.arange(horizon)[None, :] >= ln[:, None]
        flagged[outside] = False
        counts[outside] = 0
        switch[outside] = False
        score[outside] = 0.0
        first = np.where(first < ln, first, -1)
    if single:
        return Detection(int(first[0]), flagged[0], counts[0], switch[0], score[0])
    return Detection(first, flagged, counts, switch, score)
