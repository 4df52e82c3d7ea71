"""The registered ``conformal`` calibrator: split-conformal thresholds with a false-alarm bound.

The KDE thresholds are per-step quantiles: they say how often one step of a successful rollout
crosses theta, not how often a whole successful episode trips the switch (which, over a few
hundred steps, is nearly always). This calibrator states the episode-level number instead.

Split conformal prediction on successful episodes:

1. The episodes are split at random (seeded, independently of their content) into a fitting
   part (`fit_fraction`) and a conformal part of n episodes.
2. The fitting part sets a scale per component, s_i = the `scale_quantile` of component i's
   positive sigma2 over the fitting episodes' steps (the first `burn_in` steps left out).
3. Each conformal episode e gets the nonconformity score
   ``r_e = max_t kth_i max_{j in [t - window, t], j >= burn_in} sigma2[j, i] / s_i``
   (kth: the `min_components`-th largest over the components; with ``window = 0`` this is the
   k-th largest ratio at one step; with ``window = None`` the maxima run over the whole
   episode).
4. For each quantile q (alpha = 1 - q), tau_q is the ceil((n + 1) q)-th smallest r_e, and
   ``theta[q, i] = tau_q * s_i``, rounded up by a relative 1e-12 so that a crossing
   (``sigma2 >= theta``) means a ratio strictly above tau_q.

The statement (recorded as `Thresholds.false_alarm`): for a fresh successful episode
exchangeable with the calibration episodes, a peak-window switcher with ``n_peaks >= 1``, the
same `min_components`, ``window <=`` the calibrator's and ``burn_in >=`` the calibrator's fires
at theta_q with probability at most alpha. Why: if it fires at step t, `min_components`
components each crossed theta somewhere in [t - window, t], so the new episode's score exceeds
tau_q; by exchangeability the new score falls above the ceil((n + 1)(1 - alpha))-th smallest
of n scores with probability at most alpha (ties included). The probability is over the
calibration episodes and the new one; any single calibration's realised rate scatters around
it (a Beta distribution of about n observations). It needs n >= q / (1 - q) conformal episodes
(99 for q = 0.99), otherwise tau_q would be infinite: a `CalibrationError` says how many.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from fractions import Fraction
from typing import Any

import numpy as np

from ..errors import CalibrationError
from ..interfaces import ThresholdCalibrator, renamed_key_argument
from ..schemas import THETA_MAX, ConformalCalibratorConfig, FalseAlarmBound, Thresholds
from .kde import DEFAULT_QUANTILES, validate_quantiles

#: theta = tau * s * (1 + _ROUND_UP): a crossing then implies a ratio strictly above tau
_ROUND_UP = 1e-12


class ConformalCalibrator(ThresholdCalibrator):
    """Split-conformal episode-level thresholds (see the module docstring for the statement).

    Args:
        config: the validated settings (default: `ConformalCalibratorConfig()`).
    """

    needs_episodes = True

    def __init__(self, config: ConformalCalibratorConfig | None = None) -> None:
        self.config = config if config is not None else ConformalCalibratorConfig()

    def __repr__(self) -> str:
        return f"ConformalCalibrator({self.config!r})"

    def calibrate(
        self,
        samples: Any,
        quantiles: tuple[float, ...] = DEFAULT_QUANTILES,
        estimator_key: str | None = None,
        *,
        components: Sequence[int] | None = None,
        episodes: Sequence[np.ndarray] | None = None,
        checkpoint_hash: str | None = None,
    ) -> Thresholds:
        """Thresholds from successful episodes.

        Args:
            samples: accepted for the interface and not used (the pooled steps lose the
                episodes, which the method needs).
            quantiles: strictly increasing values in (0, 1); alpha = 1 - q.
            estimator_key: the identity key of the estimator the variances came from
                (`estimator_key_of`), stored in the record: thresholds bind to it.
            components: the action-component index of each column (default 0..A-1).
            episodes: one `(T_e, A)` sigma2 array per successful episode (required).
            checkpoint_hash: deprecated, the old name of `estimator_key` (warned about).

        Raises:
            CalibrationError: no episodes, bad arrays, too few episodes for a quantile.
        """
        key = renamed_key_argument(estimator_key, checkpoint_hash, "ConformalCalibrator.calibrate")
        qs = validate_quantiles(quantiles)
        if any(b <= a for a, b in itertools.pairwise(qs)):
            raise CalibrationError(
                f"quantiles {list(qs)} must be strictly increasing. Fix: sort them, e.g. "
                "0.9,0.95,0.99."
            )
        eps = _validate_episodes(episodes)
        n_comp = eps[0].shape[1]
        comps = list(range(n_comp)) if components is None else [int(c) for c in components]
        if len(comps) != n_comp:
            raise CalibrationError(
                f"components {comps} names {len(comps)} components but the episodes have "
                f"{n_comp} columns. Fix: pass one index per column."
            )
        cfg = self.config
        if cfg.min_components > n_comp:
            raise CalibrationError(
                f"min_components={cfg.min_components} but only {n_comp} components are "
                "calibrated. Fix: lower min_components or calibrate more components."
            )
        fit, conf = self._split(eps)
        scales, n_samples = _scales(fit, cfg.burn_in, cfg.scale_quantile, comps)
        scores = np.array([self.score(e, scales) for e in conf])
        tau = [_conformal_quantile(scores, q, len(eps), cfg.fit_fraction) for q in qs]
        theta = [(max(t, float(np.finfo(float).tiny)) * scales * (1 + _ROUND_UP)) for t in tau]
        big = [(q, i) for q, row in zip(qs, theta) for i, v in enumerate(row) if v > THETA_MAX]
        if big:
            raise CalibrationError(
                f"component {comps[big[0][1]]}: theta at q={big[0][0]} exceeds {THETA_MAX:g} "
                "(no variance of actions inside the envelope reaches it). Fix: calibrate on "
                "the ensemble's variances (rad^2), not on values of another scale."
            )
        bound = FalseAlarmBound(
            alpha=[1.0 - q for q in qs],
            min_components=cfg.min_components,
            window=cfg.window,
            burn_in=cfg.burn_in,
            n_fit_episodes=len(fit),
            n_conformal_episodes=len(conf),
            tau=tau,
            scales=scales.tolist(),
            statement=self._statement(len(fit), len(conf)),
        )
        return Thresholds(
            quantiles=list(qs),
            components=comps,
            theta=[row.tolist() for row in theta],
            bandwidths=None,
            n_samples=n_samples,
            calibrator="conformal",
            method="split-conformal",
            estimator_key=key,
            false_alarm=bound,
        )

    def score(self, episode: np.ndarray, scales: np.ndarray) -> float:
        """One episode's nonconformity score r_e (module docstring, step 3); 0 if it is empty."""
        cfg = self.config
        z = np.asarray(episode, dtype=np.float64)[cfg.burn_in :] / scales
        if z.shape[0] == 0:
            return 0.0
        if cfg.window is None:
            m = z.max(axis=0, keepdims=True)
        else:
            m = z.copy()
            for lag in range(1, min(cfg.window, z.shape[0] - 1) + 1):
                np.maximum(m[lag:], z[:-lag], out=m[lag:])
        a = m.shape[1]
        kth = np.partition(m, a - cfg.min_components, axis=1)[:, a - cfg.min_components]
        return float(kth.max())

    def _split(self, eps: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """A seeded random split, independent of the episodes' content (exchangeability)."""
        n = len(eps)
        if n < 2:
            raise CalibrationError(
                f"{n} successful episode(s); split conformal needs some to fit the scales "
                "and some to score. Fix: calibrate on more successful episodes."
            )
        n_fit = _n_fit(n, self.config.fit_fraction)
        order = np.random.default_rng(self.config.seed).permutation(n)
        return [eps[i] for i in order[:n_fit]], [eps[i] for i in order[n_fit:]]

    def _statement(self, n_fit: int, n_conf: int) -> str:
        c = self.config
        win = "any window" if c.window is None else f"window <= {c.window}"
        return (
            f"For a fresh successful episode exchangeable with the calibration episodes, a "
            f"peak-window switcher with n_peaks >= 1, min_components = {c.min_components}, "
            f"{win} and burn_in >= {c.burn_in} fires at theta_q with probability at most "
            f"alpha = 1 - q (split conformal: {n_fit} episodes set the scales, {n_conf} "
            "scored)."
        )


def _validate_episodes(episodes: Sequence[np.ndarray] | None) -> list[np.ndarray]:
    if episodes is None:
        raise CalibrationError(
            "the conformal calibrator needs the successful episodes one by one (episodes=[...] "
            "of (T_e, A) sigma2 arrays); it got None. Fix: pass episodes=, or use the 'kde' "
            "calibrator for pooled samples."
        )
    out: list[np.ndarray] = []
    for e, ep in enumerate(episodes):
        a = np.asarray(ep, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] == 0:
            raise CalibrationError(
                f"episodes[{e}] has shape {a.shape}; each episode must be a (T_e, A) array. "
                "Fix: pass sigma2[:length, components] per episode."
            )
        if out and a.shape[1] != out[0].shape[1]:
            raise CalibrationError(
                f"episodes[{e}] has {a.shape[1]} components but episodes[0] has "
                f"{out[0].shape[1]}. Fix: select the same components in every episode."
            )
        bad = int(np.count_nonzero(~np.isfinite(a)))
        if bad:
            raise CalibrationError(
                f"episodes[{e}]: {bad} of {a.size} sigma2 values are NaN or infinite. Fix: "
                "drop that episode (a non-finite variance means the estimator failed)."
            )
        if a.size and float(a.min()) < 0.0:
            raise CalibrationError(
                f"episodes[{e}]: {int(np.count_nonzero(a < 0))} negative sigma2 values (min "
                f"{float(a.min()):.6g}); variances are >= 0. Fix: pass the ensemble variance."
            )
        out.append(a)
    if not out:
        raise CalibrationError("episodes is empty. Fix: calibrate on successful episodes.")
    return out


def _scales(
    fit: list[np.ndarray], burn_in: int, q: float, comps: list[int]
) -> tuple[np.ndarray, list[int]]:
    """Per component: the q-quantile of its positive fitting sigma2, and how many there were."""
    cols = np.concatenate([e[burn_in:] for e in fit], axis=0)
    scales = np.empty(cols.shape[1])
    counts = []
    for i in range(cols.shape[1]):
        pos = cols[:, i][cols[:, i] > 0.0]
        if pos.size == 0:
            raise CalibrationError(
                f"component {comps[i]}: no positive sigma2 among the {cols.shape[0]} steps of "
                f"the {len(fit)} fitting episodes (after burn_in={burn_in}), so it has no "
                "scale. Fix: check the estimator (identical members?) or add episodes."
            )
        scales[i] = float(np.quantile(pos, q))
        counts.append(int(pos.size))
    return scales, counts


def _n_fit(n: int, fit_fraction: float) -> int:
    """Episodes in the fitting part: fit_fraction * n rounded half up, 1 .. n - 1."""
    return min(n - 1, max(1, int(fit_fraction * n + 0.5)))


def _conformal_quantile(scores: np.ndarray, q: float, n_total: int, fit_fraction: float) -> float:
    """The ceil((n + 1) q)-th smallest score; raises when that rank exceeds n (tau = inf)."""
    n = scores.size
    # the quantile as the decimal it was written as, so (n + 1) q is exact (0.9 * 10 = 9)
    rank = math.ceil(Fraction(repr(q)) * (n + 1))
    if rank > n:
        need = math.ceil(Fraction(repr(q)) / (1 - Fraction(repr(q))))
        total = need + 1
        while total - _n_fit(total, fit_fraction) < need:
            total += 1
        raise CalibrationError(
            f"q={q}: split conformal needs at least {need} scored episodes (n >= q / (1 - q)) "
            f"but {n_total} successful episodes leave {n} after the fitting part "
            f"(fit_fraction={fit_fraction}); tau would be infinite. Fix: calibrate on at least "
            f"{total} successful episodes, lower fit_fraction, or drop q={q}."
        )
    return float(np.sort(scores)[rank - 1])
