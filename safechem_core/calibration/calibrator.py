"""The registered ``kde`` calibrator: `kde_fit` wrapped into a `Thresholds` record."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import CalibrationError, ConfigError
from ..interfaces import ThresholdCalibrator, renamed_key_argument
from ..schemas import THETA_MAX, CalibratorConfig, Thresholds
from .kde import DEFAULT_QUANTILES, as_components, kde_fit


class KdeCalibrator(ThresholdCalibrator):
    """Gaussian KDE (Scott's bandwidth) quantile thresholds per component (paper Eq. 6).

    The settings are `CalibratorConfig`'s: `method` (``"exact"`` root-finds the exact KDE CDF,
    ``"binned"`` uses an FFT on a grid) and `n_bins` (the binned method's minimum grid size).

    Args:
        config: the validated settings (default: `CalibratorConfig()`); by name:
            ``create("calibrator", "kde", method="binned")``.

    Raises:
        ConfigError: `config` is not a `CalibratorConfig`.
    """

    def __init__(self, config: CalibratorConfig | None = None) -> None:
        if config is not None and not isinstance(config, CalibratorConfig):
            raise ConfigError(
                f"KdeCalibrator: config is {config!r} ({type(config).__name__}), not a "
                "CalibratorConfig. Fix: KdeCalibrator(CalibratorConfig(method='binned')) or "
                "create('calibrator', 'kde', method='binned')."
            )
        self.config: CalibratorConfig = config if config is not None else CalibratorConfig()

    @classmethod
    def from_config(cls, cfg: CalibratorConfig) -> KdeCalibrator:
        """The same as ``KdeCalibrator(cfg)``; kept because the core's registration
        (`safechem_core.builtin`) and `safechem-shield calibrate` still name it."""
        return cls(cfg)

    def __repr__(self) -> str:
        return f"KdeCalibrator({self.config!r})"

    def calibrate(
        self,
        samples: Any,
        quantiles: tuple[float, ...] = DEFAULT_QUANTILES,
        estimator_key: str | None = None,
        components: Sequence[int] | None = None,
        episodes: Sequence[np.ndarray] | None = None,
        *,
        checkpoint_hash: str | None = None,
    ) -> Thresholds:
        """Thresholds from the variances of successful rollouts.

        Args:
            samples: `(N, A)` array or a list of A 1-D arrays (ragged) of sigma2 values; zeros
                (padding) are dropped.
            quantiles: strictly increasing values in (0, 1).
            estimator_key: the identity key of the estimator the variances came from
                (`estimator_key_of`), stored in the record: thresholds bind to it.
            components: the action-component index of each of the A columns (default 0..A-1);
                recorded in the thresholds and used in error messages.
            episodes: accepted for the interface and not used: the KDE pools the steps, so
                `samples` holds everything it needs.
            checkpoint_hash: deprecated, the old name of `estimator_key` (warned about).

        Raises:
            CalibrationError: bad samples or quantiles (the message names the component).
        """
        key = renamed_key_argument(estimator_key, checkpoint_hash, "KdeCalibrator.calibrate")
        qs = tuple(float(q) for q in quantiles)
        if any(b <= a for a, b in itertools.pairwise(qs)):
            raise CalibrationError(
                f"quantiles {list(qs)} must be strictly increasing. Fix: sort them, e.g. "
                "0.9,0.95,0.99."
            )
        cols = as_components(samples)
        comps = list(range(len(cols))) if components is None else [int(c) for c in components]
        if len(comps) != len(cols):
            raise CalibrationError(
                f"components {comps} names {len(comps)} components but samples has "
                f"{len(cols)}. Fix: pass one index per column of samples."
            )
        fit = kde_fit(cols, qs, self.config.method, n_bins=self.config.n_bins, labels=comps)
        theta = fit.theta
        if not np.all(np.isfinite(theta)):
            r, i = np.argwhere(~np.isfinite(theta))[0]
            raise CalibrationError(
                f"component {comps[i]}: theta at q={qs[r]} is {theta[r, i]} (the samples' "
                "spread overflows the KDE). Fix: check the samples for extreme values, or "
                "calibrate on variances of a sane scale."
            )
        if np.any(theta > THETA_MAX):
            r, i = np.argwhere(theta > THETA_MAX)[0]
            raise CalibrationError(
                f"component {comps[i]}: theta at q={qs[r]} is {theta[r, i]:.6g}, above "
                f"{THETA_MAX:g} (no variance of actions inside the envelope reaches it). Fix: "
                "calibrate on the ensemble's variances (rad^2), not on values of another scale."
            )
        if np.any(theta < 0.0):
            r, i = np.argwhere(theta < 0.0)[0]
            raise CalibrationError(
                f"component {comps[i]}: theta at q={qs[r]} is {theta[r, i]:.6g} < 0 (the KDE "
                "puts that much mass below zero). Fix: use a larger quantile."
            )
        return Thresholds(
            quantiles=list(qs),
            components=comps,
            theta=theta.tolist(),
            bandwidths=fit.bandwidths.tolist(),
            n_samples=[int(n) for n in fit.n_samples],
            method=fit.method,
            estimator_key=key,
        )
