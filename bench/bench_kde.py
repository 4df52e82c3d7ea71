"""`kde_thresholds` exact / binned vs a scipy reference, 7 components, N samples each.

    python bench/bench_kde.py [--sizes 1e4,1e5,1e6] [--reference-max 1e6]

The reference is `scipy.stats.gaussian_kde`: its CDF by `integrate_box_1d`, root-found with
`scipy.optimize.brentq` (xtol 1e-14 x the median), per component and quantile. Relative errors
are max over the 7 components x 3 quantiles. Above --reference-max the reference is skipped
(and the binned error is then reported against exact only).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import brentq
from scipy.stats import gaussian_kde

from safechem_core.calibration import kde_thresholds

QS = (0.90, 0.95, 0.99)
DISTRIBUTIONS = (
    "lognormal(-3, 1)",
    "gamma(2, 0.01)",
    "mixture 0.8 lognormal(-4, .3) + 0.2 lognormal(-1, .5)",
    "pareto(1.5) heavy tail",
    "exponential(1e-2)",
    "lognormal(-6, 2) wide",
    "cauchy^2 x 1e-4 very heavy tail",
)


def components(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    k = n * 4 // 5
    return [
        rng.lognormal(-3.0, 1.0, n),
        rng.gamma(2.0, 0.01, n),
        np.concatenate([rng.lognormal(-4, 0.3, k), rng.lognormal(-1, 0.5, n - k)]),
        (rng.pareto(1.5, n) + 1.0) * 1e-3,
        rng.exponential(1e-2, n),
        rng.lognormal(-6.0, 2.0, n),
        rng.standard_cauchy(n) ** 2 * 1e-4,
    ]


def reference(cols: list[np.ndarray]) -> np.ndarray:
    out = np.empty((len(QS), len(cols)))
    for i, x in enumerate(cols):
        kde = gaussian_kde(x)
        h = float(np.sqrt(kde.covariance[0, 0]))
        lo, hi = x.min() - 10 * h, x.max() + 10 * h
        scale = float(np.median(x))
        for r, q in enumerate(QS):
            out[r, i] = brentq(
                lambda v, q=q, kde=kde: kde.integrate_box_1d(-np.inf, v) - q,
                lo,
                hi,
                xtol=1e-14 * scale,
                rtol=1e-15,
            )
    return out


def timed(fn, repeat: int = 3):  # type: ignore[no-untyped-def]
    best, result = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a / b - 1.0)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", default="1e4,1e5,1e6")
    ap.add_argument("--reference-max", type=float, default=1e6)
    args = ap.parse_args()
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    print("components:", "; ".join(DISTRIBUTIONS))
    print(f"quantiles {QS}; times are for all 7 components (best of 3; reference: 1 run)")
    head = (
        f"{'N':>9}  {'exact s':>8}  {'binned s':>9}  {'scipy s':>8}  {'exact/ref':>10}  "
        f"{'binned/ref':>10}  {'binned/exact':>12}  {'scipy/exact':>11}  {'scipy/binned':>12}"
    )
    print(head)
    kde_thresholds(components(1000), QS, "binned")  # warm caches
    for n in sizes:
        cols = components(n)
        t_exact, exact = timed(lambda cols=cols: kde_thresholds(cols, QS, "exact"))
        t_binned, binned = timed(lambda cols=cols: kde_thresholds(cols, QS, "binned"))
        if n <= args.reference_max:
            t_ref, ref = timed(lambda cols=cols: reference(cols), repeat=1)
            cells = [f"{t_ref:8.3f}", f"{rel(exact, ref):10.2e}", f"{rel(binned, ref):10.2e}"]
            ratios = [f"{t_ref / t_exact:11.1f}", f"{t_ref / t_binned:12.1f}"]
        else:
            cells = [f"{'skipped':>8}", f"{'-':>10}", f"{'-':>10}"]
            ratios = [f"{'-':>11}", f"{'-':>12}"]
        print(
            f"{n:>9}  {t_exact:8.3f}  {t_binned:9.4f}  {cells[0]}  {cells[1]}  {cells[2]}  "
            f"{rel(binned, exact):12.2e}  {ratios[0]}  {ratios[1]}"
        )
        if n > args.reference_max:
            print(
                f"  (scipy reference skipped above N = {args.reference_max:.0e}; "
                "pass --reference-max to run it)"
            )
    print("targets: binned 7 x 1e6 <= 0.2 s; exact within 1e-6 and binned within 1e-4 of scipy")


if __name__ == "__main__":
    main()
