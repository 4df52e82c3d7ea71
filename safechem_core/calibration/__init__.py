"""KDE threshold calibration (paper Eqs. 3-6): the `kde` calibrator and its numerical core."""

from __future__ import annotations

from .calibrator import KdeCalibrator
from .kde import (
    DEFAULT_QUANTILES,
    METHODS,
    KdeFit,
    as_components,
    kde_cdf,
    kde_fit,
    kde_thresholds,
    positive_samples,
    scott_bandwidth,
)

__all__ = [
    "DEFAULT_QUANTILES",
    "METHODS",
    "KdeCalibrator",
    "KdeFit",
    "as_components",
    "kde_cdf",
    "kde_fit",
    "kde_thresholds",
    "positive_samples",
    "scott_bandwidth",
]
