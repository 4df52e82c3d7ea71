"""Confidence intervals for rates and for differences of paired outcomes."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import ConfigError

#: two-sided 95 % normal quantile
Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval of a binomial rate (95 % by default); None for n = 0."""
    if n < 0 or not 0 <= successes <= n:
        raise ConfigError(f"wilson_interval({successes}, {n}): need 0 <= successes <= n")
    if n == 0:
        return None
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def bootstrap_ci(
    statistic: Callable[[np.ndarray], float | None],
    n_items: int,
    n_resamples: int = 1000,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[float, float] | None:
    """Percentile bootstrap interval of `statistic(indices)` over `n_items` resampled items.

    `statistic` gets an `(n_items,)` int array of resampled indices and returns a number, or
    None where it is undefined on that resample (e.g. AUROC with one class); those resamples
    are dropped. None when fewer than half of them are defined.
    """
    if n_items < 1:
        return None
    rng = np.random.default_rng(seed)
    values = []
    for _ in range(n_resamples):
        v = statistic(rng.integers(0, n_items, n_items))
        if v is not None and np.isfinite(v):
            values.append(float(v))
    if len(values) < n_resamples // 2:
        return None
    lo, hi = np.quantile(values, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def paired_difference_ci(
    a: np.ndarray, b: np.ndarray, n_resamples: int = 2000, seed: int = 0
) -> tuple[float, tuple[float, float] | None]:
    """Mean of `a - b` over paired episodes (same seeds) and its 95 % bootstrap interval."""
    x = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    if x.ndim != 1:
        raise ConfigError(f"paired outcomes must be 1-D of equal length; got {np.shape(a)}")
    if x.size == 0:
        return float("nan"), None
    ci = bootstrap_ci(lambda idx: float(x[idx].mean()), x.size, n_resamples, seed)
    return float(x.mean()), ci
