"""`check_calibrator` passes the real calibrator and catches doubles that break one rule each."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import safechem_core
from safechem_core.calibration import ConformalCalibrator, KdeCalibrator, as_components
from safechem_core.errors import ConformanceError
from safechem_core.schemas import ConformalCalibratorConfig, Thresholds
from safechem_core.testing import check_calibrator

QS = (0.9, 0.95, 0.99)


@pytest.mark.parametrize("method", ["exact", "binned"])
def test_registered_calibrator_passes(method: str) -> None:
    check_calibrator(lambda: safechem_core.create("calibrator", "kde", method=method))


@pytest.mark.parametrize(
    "config",
    [
        {},
        {"window": None},
        {"window": 0, "min_components": 1},
        {"fit_fraction": 0.25, "burn_in": 5, "scale_quantile": 1.0, "seed": 3},
    ],
)
def test_conformal_calibrator_passes(config: dict[str, Any]) -> None:
    check_calibrator(lambda: safechem_core.create("calibrator", "conformal", **config))


class NotACalibrator:
    def calibrate(self, samples: Any, quantiles: Any = (), estimator_key: Any = None) -> Any:
        return KdeCalibrator().calibrate(samples, quantiles, estimator_key)


class ReturnsDict(KdeCalibrator):
    def calibrate(self, samples, quantiles=QS, estimator_key=None, **kw):
        return super().calibrate(samples, quantiles, estimator_key).model_dump()


class Tweak(KdeCalibrator):
    """Calls the real calibrator, then lets a subclass alter the record."""

    def alter(self, rec: Thresholds, samples: Any) -> dict[str, Any]:
        return {}

    def calibrate(self, samples, quantiles=QS, estimator_key=None, **kw):
        rec = super().calibrate(samples, quantiles, estimator_key)
        return rec.model_copy(update=self.alter(rec, samples))


class DropsHash(Tweak):
    def alter(self, rec, samples):
        return {"estimator_key": None}


class MiscountsSamples(Tweak):
    def alter(self, rec, samples):
        return {"n_samples": [n + 1 for n in rec.n_samples]}


class RowsReversed(Tweak):
    def alter(self, rec, samples):
        return {"theta": rec.theta[::-1]}


class WrongQuantile(Tweak):
    def alter(self, rec, samples):  # theta for q - 0.2
        cols = as_components(samples)
        return {"theta": [[float(np.quantile(c, q - 0.2)) for c in cols] for q in rec.quantiles]}


class OrderDependent(KdeCalibrator):
    def calibrate(self, samples, quantiles=QS, estimator_key=None, **kw):
        cols = as_components(samples)
        rec = super().calibrate([c[:-1] for c in cols], quantiles, estimator_key)
        return rec.model_copy(update={"n_samples": [int(np.sum(c > 0)) for c in cols]})


class UsesZeros(Tweak):
    def alter(self, rec, samples):
        cols = as_components(samples)
        theta = [[float(np.quantile(c, q)) for c in cols] for q in rec.quantiles]
        return {"theta": theta} if any(np.any(c == 0) for c in cols) else {}


class Stateful(Tweak):
    calls = 0

    def alter(self, rec, samples):
        Stateful.calls += 1
        return {"theta": (np.asarray(rec.theta) * (1 + 1e-3 * Stateful.calls)).tolist()}


class NoArrays(KdeCalibrator):
    def calibrate(self, samples, quantiles=QS, estimator_key=None, **kw):
        if isinstance(samples, np.ndarray):
            raise TypeError("lists only")
        return super().calibrate(samples, quantiles, estimator_key)


class AcceptsNegative(KdeCalibrator):
    def calibrate(self, samples, quantiles=QS, estimator_key=None, **kw):
        cols = as_components(samples)
        rec = super().calibrate([np.abs(c) for c in cols], quantiles, estimator_key)
        return rec


class OldSignature(KdeCalibrator):
    def calibrate(self, samples, quantiles=QS, estimator_key=None):  # type: ignore[override]
        return super().calibrate(samples, quantiles, estimator_key)


class StepScoreClaimsWindow(ConformalCalibrator):
    """Scores single steps (window 0) but states the bound for windows up to 10."""

    def __init__(self) -> None:
        super().__init__(ConformalCalibratorConfig(window=0))

    def calibrate(self, samples, quantiles=QS, estimator_key=None, **kw):
        rec = super().calibrate(samples, quantiles, estimator_key, **kw)
        assert rec.false_alarm is not None
        return rec.model_copy(
            update={"false_alarm": rec.false_alarm.model_copy(update={"window": 10})}
        )


class UnseededSplit(ConformalCalibrator):
    calls = 0

    def __init__(self) -> None:
        UnseededSplit.calls += 1
        super().__init__(ConformalCalibratorConfig(seed=UnseededSplit.calls))


class FallsBackWithoutEpisodes(ConformalCalibrator):
    def calibrate(self, samples, quantiles=QS, estimator_key=None, **kw):
        if kw.get("episodes") is None:
            return KdeCalibrator().calibrate(samples, quantiles, estimator_key)
        return super().calibrate(samples, quantiles, estimator_key, **kw)


class NeedsEpisodesNotBool(KdeCalibrator):
    needs_episodes = "yes"  # type: ignore[assignment]


class Transposed(Tweak):
    """theta stored (A, Q): invisible when Q == A, which is why the kit uses four components."""

    def alter(self, rec, samples):
        return {"theta": np.asarray(rec.theta).T.tolist()}


class RaisesValueError(KdeCalibrator):
    def calibrate(self, samples, quantiles=QS, estimator_key=None, **kw):
        cols = as_components(samples)
        if any(np.any(np.asarray(c) < 0) for c in cols):
            raise ValueError("negative")
        return super().calibrate(samples, quantiles, estimator_key, **kw)


class EpisodesTransposed(ConformalCalibrator):
    """An episode calibrator storing theta (A, Q); the episode kit uses 4 components for it."""

    def calibrate(self, samples, quantiles=QS, estimator_key=None, **kw):
        rec = super().calibrate(samples, quantiles, estimator_key, **kw)
        return rec.model_copy(update={"theta": np.asarray(rec.theta).T.tolist()})


class EpisodesValueError(ConformalCalibrator):
    def calibrate(self, samples, quantiles=QS, estimator_key=None, **kw):
        if kw.get("episodes") is None:
            raise ValueError("no episodes")
        return super().calibrate(samples, quantiles, estimator_key, **kw)


@pytest.mark.parametrize(
    ("double", "match"),
    [
        (Transposed, r"theta has shape \(4, 3\), expected \(3, 4\)"),
        (EpisodesTransposed, r"theta has shape \(4, 3\), expected \(3, 4\)"),
        (EpisodesValueError, "episodes=None raised ValueError .*not a CalibrationError"),
        (RaisesValueError, "negative samples raised ValueError .*not a CalibrationError"),
        (OldSignature, "calibrate\\(\\) does not take the components= and episodes= keywords"),
        (StepScoreClaimsWindow, r"at q=0\.9 a peak-window switcher .* fired on 0\.\d+ of 1000"),
        (UnseededSplit, "a fresh instance on the same episodes gave different thresholds"),
        (FallsBackWithoutEpisodes, "episodes=None was accepted"),
        (NeedsEpisodesNotBool, "needs_episodes is 'yes', not a bool"),
        (NotACalibrator, "NotACalibrator: is not a ThresholdCalibrator"),
        (ReturnsDict, "returned dict, not a Thresholds record"),
        (DropsHash, "estimator_key='conformance-check-hash' was passed"),
        (MiscountsSamples, "n_samples is .* positive samples"),
        (RowsReversed, "theta is not non-decreasing in the quantile"),
        (WrongQuantile, r"component 0: 0\.\d+ of the samples lie below theta at q=0.9"),
        (Stateful, "a second call on the same samples gave different thresholds"),
        (OrderDependent, "shuffling the samples of each component changed theta"),
        (UsesZeros, "zero padding changed the result"),
        (NoArrays, r"an \(N, A\) array raised TypeError"),
        (AcceptsNegative, "negative samples was accepted. Fix: raise"),
    ],
)
def test_each_broken_rule_is_reported(double: type, match: str) -> None:
    with pytest.raises(ConformanceError, match=match):
        check_calibrator(double)
