"""Threshold calibration: the `kde` calibrator (paper Eqs. 3-6) and the `conformal` one."""

from __future__ import annotations

from .calibrator import KdeCalibrator
from .conformal import ConformalCalibrator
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
    "ConformalCalibrator",
    "KdeCalibrator",
    "KdeFit",
    "as_components",
    "kde_cdf",
    "kde_fit",
    "kde_thresholds",
    "positive_samples",
    "scott_bandwidth",
]
