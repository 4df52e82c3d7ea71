"""`check_calibrator` for calibrators that need whole episodes (``needs_episodes = True``).

The episodes are synthetic successful rollouts: per episode a random length and a random
level, per step log-normal variances, so episodes differ as real ones do. Where the record
states a false-alarm bound (`Thresholds.false_alarm`), a peak-window switcher of the stated
kind runs over fresh episodes from the same generator and must stay within the bound plus
sampling slack.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import CalibrationError
from ..schemas import Thresholds
from ._checks import expect_array, fail
from .calibrator import HASH, QUANTILES, pipeline_calibrate

#: four components against three quantiles, so that a theta stored transposed, (A, Q) instead
#: of (Q, A), has the wrong shape
N_COMPONENTS = 4
#: enough scored episodes for q = 0.99 with any fit fraction up to 0.5
N_EPISODES = 240
N_FRESH = 1000


def episodes(n: int, seed: int, n_components: int = N_COMPONENTS) -> list[np.ndarray]:
    """`n` synthetic successful episodes, `(T_e, A)` sigma2 each (T_e in 30..120)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        length = int(rng.integers(30, 121))
        level = rng.normal(-4.0, 0.3)
        out.append(np.exp(level + 0.6 * rng.standard_normal((length, n_components))))
    return out


def _pooled(eps: list[np.ndarray]) -> list[np.ndarray]:
    return [np.concatenate([e[:, i] for e in eps]) for i in range(eps[0].shape[1])]


def _calibrate(cal: Any, eps: list[np.ndarray]) -> Thresholds:
    """The pipeline's call (pooled samples, the episodes, components=, episodes=)."""
    return pipeline_calibrate(cal, _pooled(eps), eps)


def _check_record(cal: Any, rec: Thresholds) -> None:
    theta = np.asarray(rec.theta, dtype=np.float64)
    expect_array(
        cal,
        theta,
        "theta",
        (len(QUANTILES), N_COMPONENTS),
        dtype_kind="f",
        finite=True,
        fix="one row per quantile, one column per component",
    )
    if list(rec.quantiles) != list(QUANTILES):
        fail(cal, f"the record's quantiles are {rec.quantiles}", "store the quantiles given")
    if rec.components != list(range(N_COMPONENTS)):
        fail(cal, f"components is {rec.components}", "store the components argument")
    if rec.estimator_key != HASH:
        fail(cal, "the estimator key was not stored", "store the estimator_key argument")
    if np.any(np.diff(theta, axis=0) < 0):
        fail(cal, f"theta is not non-decreasing in q: {theta.tolist()}", "check the row order")


def _check_determinism(cal: Any, make: Callable[[], Any], rec: Thresholds, rtol: float) -> None:
    eps = episodes(N_EPISODES, seed=1)
    for other, who in (
        (_calibrate(cal, eps), "a second call"),
        (_calibrate(make(), eps), "a fresh instance"),
    ):
        if not np.allclose(other.theta, rec.theta, rtol=rtol, atol=0):
            fail(
                cal,
                f"{who} on the same episodes gave different thresholds",
                "seed any randomness (e.g. the split) from the config; keep no state",
            )


def _check_bound(cal: Any, rec: Thresholds) -> None:
    """A stated bound holds on fresh episodes (binomial + calibration slack, 3 sd)."""
    fa = rec.false_alarm
    if fa is None:
        return
    from ..switching import detect

    fresh = episodes(N_FRESH, seed=99)
    lengths = np.array([e.shape[0] for e in fresh])
    padded = np.zeros((len(fresh), int(lengths.max()), N_COMPONENTS))
    for i, e in enumerate(fresh):
        padded[i, : e.shape[0]] = e
    window = fa.window if fa.window is not None else int(lengths.max())
    n_cal = fa.n_conformal_episodes
    for r, q in enumerate(rec.quantiles):
        det = detect(
            padded,
            np.asarray(rec.theta[r]),
            lengths=lengths,
            window=window,
            n_peaks=1,
            min_components=fa.min_components,
            burn_in=fa.burn_in,
        )
        rate, alpha = float(np.mean(np.asarray(det.first_switch) >= 0)), fa.alpha[r]
        slack = 3.0 * np.sqrt(alpha * (1 - alpha) * (1 / n_cal + 1 / N_FRESH)) + 1 / (n_cal + 1)
        if rate > alpha + slack:
            fail(
                cal,
                f"at q={q} a peak-window switcher (n_peaks=1, window={window}, min_components="
                f"{fa.min_components}, burn_in={fa.burn_in}) fired on {rate:.3f} of {N_FRESH} "
                f"fresh nominal episodes; the record states at most {alpha:.3f} (slack "
                f"{slack:.3f})",
                "derive theta from the episode-level scores the statement is about",
            )


def _check_rejects_bad_episodes(cal: Any) -> None:
    good = episodes(N_EPISODES, seed=5)
    nan = [e.copy() for e in good]
    nan[3][4, 1] = np.nan
    neg = [e.copy() for e in good]
    neg[7][0, 0] = -1.0
    cases: dict[str, Any] = {
        "episodes=None": None,
        "an episode with a NaN variance": nan,
        "an episode with a negative variance": neg,
        "episodes with different numbers of components": [*good[:-1], good[-1][:, :-1]],
        "3 episodes (too few for q=0.99)": good[:3],
    }
    comps = list(range(N_COMPONENTS))
    for what, eps in cases.items():
        try:
            cal.calibrate(_pooled(good), QUANTILES, HASH, components=comps, episodes=eps)
        except CalibrationError as exc:
            if not str(exc):
                fail(cal, f"{what} raised an error with no message", "say what is wrong")
        except Exception as exc:  # the contract names the type: callers catch exactly it
            fail(
                cal,
                f"{what} raised {type(exc).__name__} ({exc}), not a CalibrationError",
                "raise safechem_core.errors.CalibrationError naming the episode and the fix",
            )
        else:
            fail(
                cal,
                f"{what} was accepted",
                "raise safechem_core.errors.CalibrationError naming the episode and the fix",
            )


def check_episode_calibrator(cal: Any, make: Callable[[], Any], rtol: float) -> None:
    """The checks for ``needs_episodes = True`` (called by `check_calibrator`)."""
    rec = _calibrate(cal, episodes(N_EPISODES, seed=1))
    _check_record(cal, rec)
    _check_determinism(cal, make, rec, rtol)
    _check_bound(cal, rec)
    _check_rejects_bad_episodes(cal)
