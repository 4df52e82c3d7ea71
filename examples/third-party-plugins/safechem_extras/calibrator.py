"""The ``split-quantile`` calibrator: per-step split-conformal quantiles of the variances.

For component i with n positive calibration variances x_(1) <= ... <= x_(n) (the successful
steps), theta[q, i] = margin * x_(k) with k = ceil((n + 1) q). If the variances of a fresh
successful step are exchangeable with the calibration steps, it crosses theta (sigma2 >= theta,
margin 1) with probability at most 1 - q + 1 / (n + 1) (split conformal prediction, per step;
the steps of one episode are not independent, so this is a per-step statement, not an episode
one). It needs n >= q / (1 - q) samples: fewer is a `CalibrationError` saying how many.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from safechem_core.calibration import as_components, positive_samples
from safechem_core.errors import CalibrationError
from safechem_core.interfaces import ThresholdCalibrator
from safechem_core.schemas import Thresholds

from .config import SplitQuantileConfig


def conformal_rank(n: int, q: float) -> int:
    """k = ceil((n + 1) q), the 1-based rank of the conformal q-quantile of n samples."""
    return math.ceil((n + 1) * q - 1e-9)  # (n + 1) * 0.9 may land a hair above an integer


class SplitQuantileCalibrator(ThresholdCalibrator):
    """Per-step split-conformal thresholds (see the module docstring for the statement).

    Args:
        config: the validated settings (default: `SplitQuantileConfig()`).
    """

    def __init__(self, config: SplitQuantileConfig | None = None) -> None:
        self.config = config if config is not None else SplitQuantileConfig()

    def calibrate(
        self,
        samples: Any,
        quantiles: tuple[float, ...] = (0.90, 0.95, 0.99),
        estimator_key: str | None = None,
        *,
        components: Sequence[int] | None = None,
        episodes: Sequence[np.ndarray] | None = None,
    ) -> Thresholds:
        """Thresholds from the variances of successful steps.

        Args:
            samples: `(N, A)` array or a list of A 1-D arrays of sigma2 (zeros are padding).
            quantiles: strictly increasing, in (0, 1).
            estimator_key: the estimator's identity key, stored in the record (thresholds
                bind to it).
            components: the action component of each column (default 0..A-1).
            episodes: not used (the method pools the steps).

        Raises:
            CalibrationError: bad samples or quantiles, too few samples for a quantile.
        """
        qs = [float(q) for q in quantiles]
        if not qs or any(not 0.0 < q < 1.0 for q in qs):
            raise CalibrationError(f"quantiles {qs}: each must lie in (0, 1). Fix: e.g. 0.9,0.99.")
        if any(b <= a for a, b in itertools.pairwise(qs)):
            raise CalibrationError(f"quantiles {qs} must be strictly increasing. Fix: sort them.")
        cols = as_components(samples)
        comps = list(range(len(cols))) if components is None else [int(c) for c in components]
        if len(comps) != len(cols):
            raise CalibrationError(
                f"components {comps} names {len(comps)} components but samples has "
                f"{len(cols)} columns. Fix: pass one component index per column."
            )
        pos = [np.sort(positive_samples(c, f"component {i}")) for i, c in zip(comps, cols)]
        theta = [[self._theta(x, q, i) for i, x in zip(comps, pos)] for q in qs]
        return Thresholds(
            quantiles=qs,
            components=comps,
            theta=theta,
            n_samples=[int(x.size) for x in pos],
            calibrator="split-quantile",
            method="split-conformal",
            estimator_key=estimator_key,
        )

    def _theta(self, sorted_x: np.ndarray, q: float, component: int) -> float:
        n = int(sorted_x.size)
        k = conformal_rank(n, q)
        if k > n:
            need = math.ceil(q / (1.0 - q) - 1e-9)
            raise CalibrationError(
                f"component {component}: {n} positive samples are too few for q={q} (the "
                f"conformal rank ceil((n + 1) q) = {k} exceeds n). Fix: calibrate on at least "
                f"{need} successful steps, or drop q={q}."
            )
        return self.config.margin * float(sorted_x[k - 1])
