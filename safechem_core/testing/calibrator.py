"""`check_calibrator`: the contract every `ThresholdCalibrator` plugin must meet.

Every call is made the way the pipeline makes it: ``calibrate(samples, quantiles,
estimator_key, components=..., episodes=...)``, the key positionally (a calibrator whose third
parameter still has its old name ``checkpoint_hash`` passes). A calibrator that pools the steps
(``needs_episodes = False``, e.g. ``kde``) is checked on ragged samples: theta near each
component's q-quantile, invariant to sample order and zero padding. One with
``needs_episodes = True`` (e.g. ``conformal``) is checked on whole episodes instead, and a
`false_alarm` statement in its record is checked on fresh episodes from the same generator.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import CalibrationError, ConformanceError
from ..interfaces import ThresholdCalibrator
from ..schemas import Thresholds
from ._checks import expect_array, fail

QUANTILES: tuple[float, ...] = (0.90, 0.95, 0.99)
HASH = "conformance-check-hash"


def _samples() -> list[np.ndarray]:
    """Four ragged, strictly positive components (variance-like scales): four, not three, so
    that a theta stored transposed, (A, Q) instead of (Q, A), has the wrong shape."""
    rng = np.random.default_rng(2718)
    return [
        rng.lognormal(-4.0, 0.8, 700),
        rng.gamma(2.0, 0.02, 450),
        np.concatenate([rng.lognormal(-5.0, 0.3, 400), rng.lognormal(-2.5, 0.4, 100)]),
        rng.lognormal(-3.0, 0.5, 550),
    ]


def pipeline_calibrate(
    cal: Any, samples: Any, episodes: list[np.ndarray] | None = None
) -> Thresholds:
    """``cal.calibrate(samples, QUANTILES, HASH, components=0..A-1, episodes=episodes)``;
    fails with the fix when the keywords are missing or the result is not a `Thresholds`."""
    n_comp = len(samples) if isinstance(samples, list) else int(np.shape(samples)[-1])
    try:
        out = cal.calibrate(
            samples, QUANTILES, HASH, components=list(range(n_comp)), episodes=episodes
        )
    except TypeError as exc:
        if "unexpected keyword" not in str(exc):
            raise
        fail(
            cal,
            f"calibrate() does not take the components= and episodes= keywords ({exc})",
            "declare calibrate(samples, quantiles, estimator_key, *, components=None, "
            "episodes=None) as ThresholdCalibrator does; the pipeline passes both",
        )
    if not isinstance(out, Thresholds):
        fail(
            cal,
            f"calibrate() returned {type(out).__name__}, not a Thresholds record",
            "return safechem_core.schemas.Thresholds",
        )
    assert isinstance(out, Thresholds)
    return out


def _theta(rec: Thresholds) -> np.ndarray:
    return np.asarray(rec.theta, dtype=np.float64)


def _check_is_calibrator(cal: Any) -> None:
    if not isinstance(cal, ThresholdCalibrator):
        fail(
            cal,
            "is not a ThresholdCalibrator",
            "subclass safechem_core.interfaces.ThresholdCalibrator",
        )


def _check_record(cal: Any, rec: Thresholds, samples: list[np.ndarray]) -> None:
    n_a = len(samples)
    if list(rec.quantiles) != list(QUANTILES):
        fail(
            cal,
            f"the record's quantiles are {rec.quantiles}, asked for {list(QUANTILES)}",
            "store the quantiles you were given, in order",
        )
    expect_array(
        cal,
        _theta(rec),
        "theta",
        (len(QUANTILES), n_a),
        dtype_kind="f",
        finite=True,
        fix="one row per quantile, one column per component",
    )
    if len(rec.components) != n_a:
        fail(
            cal,
            f"the record lists {len(rec.components)} components for {n_a} columns",
            "one component index per column of samples",
        )
    bw = np.asarray(rec.bandwidths if rec.bandwidths is not None else [], dtype=np.float64)
    if not (np.all(np.isfinite(bw)) and np.all(bw > 0)):
        fail(
            cal,
            f"bandwidths {rec.bandwidths} are not all finite and > 0",
            "report the kernel bandwidth used per component (or None without a kernel)",
        )
    if cal.needs_episodes:
        return  # n_samples counts what the method used, which the kit cannot know
    expected = [int(np.count_nonzero(s > 0)) for s in samples]
    if list(rec.n_samples) != expected:
        fail(
            cal,
            f"n_samples is {rec.n_samples}, but the components have {expected} positive samples",
            "count the non-zero samples each component was calibrated on",
        )
    if rec.estimator_key != HASH:
        fail(
            cal,
            f"estimator_key={HASH!r} was passed but the record holds {rec.estimator_key!r}",
            "store the estimator_key argument in the record",
        )


def _check_monotone(cal: Any, rec: Thresholds) -> None:
    theta = _theta(rec)
    if np.any(np.diff(theta, axis=0) < 0):
        fail(
            cal,
            f"theta is not non-decreasing in the quantile: {theta.tolist()}",
            "theta[q] = inf{v : F(v) >= q} grows with q; check the row order",
        )


def _check_quantile_sense(cal: Any, rec: Thresholds, samples: list[np.ndarray]) -> None:
    theta = _theta(rec)
    for i, s in enumerate(samples):
        for r, q in enumerate(QUANTILES):
            frac = float(np.mean(s <= theta[r, i]))
            if abs(frac - q) > 0.05:
                fail(
                    cal,
                    f"component {i}: {frac:.3f} of the samples lie below theta at q={q}",
                    "theta[q] must be the q-quantile of the fitted success distribution",
                )


def _check_determinism(
    cal: Any, make: Callable[[], Any], rec: Thresholds, samples: list[np.ndarray], rtol: float
) -> None:
    again = _theta(pipeline_calibrate(cal, samples))
    fresh = _theta(pipeline_calibrate(make(), samples))
    for other, who in ((again, "a second call"), (fresh, "a fresh instance")):
        if not np.allclose(other, _theta(rec), rtol=rtol, atol=0):
            fail(
                cal,
                f"{who} on the same samples gave different thresholds",
                "calibration must be deterministic (no unseeded randomness, no state)",
            )


def _check_order_invariance(
    cal: Any, rec: Thresholds, samples: list[np.ndarray], rtol: float
) -> None:
    rng = np.random.default_rng(0)
    shuffled = [rng.permutation(s) for s in samples]
    if not np.allclose(_theta(pipeline_calibrate(cal, shuffled)), _theta(rec), rtol=rtol, atol=0):
        fail(
            cal,
            "shuffling the samples of each component changed theta",
            "the samples are a set: the result must not depend on their order",
        )


def _check_zero_padding(cal: Any, rec: Thresholds, samples: list[np.ndarray], rtol: float) -> None:
    padded = [np.concatenate([np.zeros(k * 50), s, np.zeros(7)]) for k, s in enumerate(samples, 1)]
    out = pipeline_calibrate(cal, padded)
    if list(out.n_samples) != list(rec.n_samples) or not np.allclose(
        _theta(out), _theta(rec), rtol=rtol, atol=0
    ):
        fail(
            cal,
            "zero padding changed the result",
            "drop zeros before fitting (the paper calibrates on non-zero variances)",
        )


def _check_array_input(cal: Any, rtol: float) -> None:
    x = np.random.default_rng(5).gamma(3.0, 0.01, size=(300, 2))
    try:
        a = _theta(pipeline_calibrate(cal, x))
    except ConformanceError:
        raise
    except Exception as exc:
        fail(
            cal,
            f"an (N, A) array raised {type(exc).__name__}: {exc}",
            "accept an (N, A) array as well as a list of A 1-D arrays",
        )
    b = _theta(pipeline_calibrate(cal, [x[:, 0], x[:, 1]]))
    if not np.allclose(a, b, rtol=rtol, atol=0):
        fail(
            cal,
            "an (N, A) array and the list of its columns gave different thresholds",
            "treat column i of an (N, A) array as component i",
        )


def _check_rejects_bad_input(cal: Any) -> None:
    good = np.random.default_rng(1).gamma(2.0, 0.02, 100)
    cases = {
        "negative samples": [good, np.array([0.1, -0.2, 0.3, 0.4])],
        "NaN samples": [good, np.array([0.1, np.nan, 0.3, 0.4])],
        "a component with 1 positive sample": [good, np.array([0.0, 0.0, 0.3])],
        "a (2, 3, 4) array": np.ones((2, 3, 4)),
    }
    for what, bad in cases.items():
        try:
            cal.calibrate(bad, QUANTILES)
        except CalibrationError as exc:
            if not str(exc):
                fail(
                    cal,
                    f"{what} raised an error with no message",
                    "say which component is bad and why",
                )
        except Exception as exc:  # the contract names the type: callers catch exactly it
            fail(
                cal,
                f"{what} raised {type(exc).__name__} ({exc}), not a CalibrationError",
                "raise safechem_core.errors.CalibrationError naming the component and count",
            )
        else:
            fail(
                cal,
                f"{what} was accepted",
                "raise safechem_core.errors.CalibrationError naming the component and count",
            )


def check_calibrator(make: Callable[[], Any], *, rtol: float = 1e-6) -> None:
    """Run every calibrator check on calibrators built by `make()`.

    Args:
        make: zero-argument factory returning a fresh calibrator.
        rtol: relative tolerance for results that must agree (order, padding, array input).

    Raises:
        ConformanceError: the first broken rule, with what to fix.
    """
    cal = make()
    _check_is_calibrator(cal)
    if not isinstance(cal.needs_episodes, bool):
        fail(
            cal,
            f"needs_episodes is {cal.needs_episodes!r}, not a bool",
            "declare needs_episodes = True only when calibrate() needs episodes=",
        )
    if cal.needs_episodes:
        from .calibrator_episodes import check_episode_calibrator

        check_episode_calibrator(cal, make, rtol)
        return
    samples = _samples()
    rec = pipeline_calibrate(cal, samples)
    _check_record(cal, rec, samples)
    _check_monotone(cal, rec)
    _check_quantile_sense(cal, rec, samples)
    _check_determinism(cal, make, rec, samples, rtol)
    _check_order_invariance(cal, rec, samples, rtol)
    _check_zero_padding(cal, rec, samples, rtol)
    _check_array_input(cal, rtol)
    _check_rejects_bad_input(cal)
